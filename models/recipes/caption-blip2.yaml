# Captioning with trajectories (Tab. 7): BLIP-2 OPT-2.7B writes the action description from the first frame,
# with the trajectory's tokens in the prompt. `egotraj train --config caption-blip2 --without-trajectory` trains
# the Tab. 7 row without them. The weights are yours to supply: a local path or the Hub id below.
model: Salesforce/blip2-opt-2.7b
data: egotraj
task: caption
with_trajectory: true
output_dir: runs/caption-blip2
epochs: 30
batch_size: 8
lr_llm: 2.0e-5
lr_other: 2.0e-4
warmup_epochs: 4
n_bins: 256
rotation: rpy
max_steps_traj: 20
max_new_tokens: 32
freeze_vision: true
