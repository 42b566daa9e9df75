# The Seq2Seq baseline (paper appendix): 4 layers, 4 heads, hidden 256; trains on CPU in minutes.
model: seq2seq
data: egotraj            # the dataset directory (make demo writes ./egotraj) or a Hub id
output_dir: runs/seq2seq
epochs: 30
batch_size: 8
lr_other: 2.0e-4
warmup_epochs: 4
max_steps_traj: 20
