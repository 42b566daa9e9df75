"""The extraction stages, one module each; ``egotraj_builders.registry`` names their backends."""
