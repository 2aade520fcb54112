"""arm2air_learn: the learned side of Arm2Air (arm skeletons, transfer platform, LoRA).

It plugs into :mod:`arm2air_opt` through the warm-start protocol; ``arm2air_opt`` never
imports this package.
"""

__all__: list[str] = []
