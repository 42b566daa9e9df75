# MiniGPT-3D-style point-cloud LM (Tab. 3 "MiniGPT-3D (2.7B)"): the object's first-frame coloured cloud through a
# point tokenizer (Point-BERT-style grouping + PointNet, egotraj_models.pointcloud) into Phi-2 (2.7B), MiniGPT-3D's
# LLM, trained in MiniGPT-3D's order: first the point projector alone (the LM frozen; its embedding rows train,
# as they hold the new trajectory tokens), then the LM with LoRA beside it. MiniGPT-3D's own checkpoint (its
# mixture-of-query-experts and 2D-LLM-initialised encoder) is not loadable through transformers; the point
# tokenizer trains from scratch here. The LM weights are yours to supply: a local path or the Hub id below.
model: microsoft/phi-2
visual: points
data: egotraj
output_dir: runs/minigpt3d
batch_size: 8
lr_llm: 2.0e-5
lr_other: 2.0e-4
warmup_epochs: 4
n_bins: 256
rotation: rpy
max_steps_traj: 20
epochs: 30               # the two stages below: 10 + 20
stages:
  - {epochs: 10, train: [projector, embeddings], warmup_epochs: 1}
  - {epochs: 20, train: [projector, llm], warmup_epochs: 2,
     lora: {r: 16, lora_alpha: 32, lora_dropout: 0.05, target_modules: [q_proj, k_proj, v_proj, dense]}}
