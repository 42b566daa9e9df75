# USST (Tab. 4), the uncertainty-aware state-space transformer adapted to object 6DoF: it reads the first frame
# and the object's initial pose, not the action description (as in the paper). Trains on CPU in minutes.
model: usst
data: egotraj            # the dataset directory (make demo writes ./egotraj) or a Hub id
output_dir: runs/usst
epochs: 30
batch_size: 8
lr_other: 2.0e-4
warmup_epochs: 4
max_steps_traj: 20
# model sizes (egotraj_models.usst.USSTConfig); text: true adds the description (an ablation, not USST)
extra: {config: {hidden: 128, layers: 2, heads: 4}}
