"""egotraj_builders: raw-dataset readers, extraction stages and dataset building (``pip install egotraj[build]``)."""
