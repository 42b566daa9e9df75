# VILA 1.5 3B with trajectory tokens (Tab. 3 "VILA (3B)"). The release's llm/ + vision_tower/ + mm_projector/
# folders are assembled into transformers' LlavaForConditionalGeneration with VILA's own mlp_downsample projector
# (egotraj_models.vila); no remote code runs. The weights are yours to supply: a local copy or the Hub id below
# (downloaded on first use, never by egotraj's tests). VILA 8B: Efficient-Large-Model/Llama-3-VILA1.5-8B.
model: Efficient-Large-Model/VILA1.5-3b
data: egotraj
output_dir: runs/vila-3b
epochs: 30
batch_size: 8
lr_llm: 2.0e-5           # the LLM
lr_other: 2.0e-4         # everything else (projector, new embeddings)
warmup_epochs: 4
n_bins: 256
rotation: rpy
max_steps_traj: 20
freeze_vision: true
# Tab. 3 "Image + Depth": the depth map as a second image in the same prompt, through the same vision tower
depth: false
