"""The synthetic egocentric world: raw clips in the real Ego-Exo4D and HOT3D layouts, with exact ground truth.

Scenes are rendered on the CPU with Open3D's ``RaycastingScene`` (no OpenGL). See
``docs/ground_truth.md`` for the definitions the extraction benchmark measures against.
"""
