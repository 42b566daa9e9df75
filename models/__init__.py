"""egotraj_models: trajectory tokens in Hugging Face VLMs, training, generation and evaluation.

``pip install egotraj[models]``. The tokenizer is numpy-only; torch-backed parts import torch lazily.
"""

from egotraj_models.tokenizer import ParsedTrajectory, TrajectoryTokenizer

__all__ = ["ParsedTrajectory", "TrajectoryTokenizer"]
