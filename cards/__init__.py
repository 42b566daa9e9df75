"""Dataset card templates (``egotraj.md``), installed as ``egotraj_builders.cards``."""
