# blip2-opt-2.7b with trajectory tokens, the paper's recipe. The weights are yours to supply: a local path or the
# Hub id below (downloaded by transformers on first use, never by egotraj's tests).
model: Salesforce/blip2-opt-2.7b
data: egotraj
output_dir: runs/blip2-opt-2.7b
epochs: 30
batch_size: 8
lr_llm: 2.0e-5           # the LLM
lr_other: 2.0e-4         # everything else (projector / Q-Former, new embeddings)
warmup_epochs: 4
n_bins: 256
rotation: rpy
max_steps_traj: 20
freeze_vision: true
# LoRA: the embeddings and lm_head (which hold the new trajectory tokens) train in full unless modules_to_save
# says otherwise; the checkpoint is saved with the LoRA weights merged, a plain transformers model.
# lora: {r: 16, lora_alpha: 32, target_modules: [q_proj, v_proj]}
