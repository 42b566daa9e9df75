# blip2-opt-2.7b with the paper's depth extension (Tab. 3 "Image + Depth"): the depth map goes through a copy
# of the pretrained image encoder (ViT, Q-Former, projection), its tokens concatenated with the image's.
# The checkpoint keeps the trained copy; `egotraj eval` and load_trained rebuild it and load its weights.
model: Salesforce/blip2-opt-2.7b
data: egotraj
output_dir: runs/blip2-opt-2.7b-depth
epochs: 30
batch_size: 8
lr_llm: 2.0e-5
lr_other: 2.0e-4
warmup_epochs: 4
n_bins: 256
rotation: rpy
max_steps_traj: 20
freeze_vision: true      # both ViTs stay at their pretrained weights; the Q-Formers and projections train
depth: true
