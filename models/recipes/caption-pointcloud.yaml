# Captioning with trajectories from the object's 3D point cloud (Tab. 7's PointLLM rows): a PointLLM-style
# PointCloudLM (Point-BERT-style grouping + PointNet tokens in place of <point_patch> placeholders) over a causal LM.
# PointLLM's own checkpoint is not loadable through transformers; the point tokenizer trains from scratch here.
# The LM weights are yours to supply: a local path or the Hub id below (PointLLM's LLM is Vicuna-7B v1.5).
model: lmsys/vicuna-7b-v1.5
visual: points
data: egotraj
task: caption
with_trajectory: true
output_dir: runs/caption-pointcloud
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
