"""arm2air_learn: the learned side of Arm2Air.

Robot arms and forward kinematics, source-domain arm scenes and planned motions, skeleton
alignment (Eq. align), the transformer transfer platform, LoRA, training stages, teachers,
checkpoints, and the learned warm start. It plugs into :mod:`arm2air_opt` through the
warm-start protocol; ``arm2air_opt`` never imports this package.

Alignment, features, arm descriptions and arm scenes need numpy only; every name that needs
torch, pytorch-kinematics or OMPL is loaded on first use, so ``import arm2air_learn`` stays
light.
"""

from __future__ import annotations

import importlib

from ._align import (AlignedPriorStart, align_many, align_skeleton, normalise_many, normalise_skeleton,
                     query_skeleton, resample_polyline, stack_skeletons)
from ._arm_scenes import SCENE_KINDS, ArmScene, generate_arm_scene, scene_point_cloud
from ._arms import ARMS, ArmSpec, arm_names, arm_urdf, load_arm, urdf_path, write_urdfs
from ._features import (EXTRA_FIELDS, GLOBAL_DIM, N_POINTS, SCENE_FIELDS, TaskBatch, TaskFeatures, TaskInput,
                        box_point_cloud, collate, features_from_scenario, mirrored, scene_features, task_from_boxes,
                        task_from_scenario, to_output, to_world)

# name -> private module, imported on first access (they need torch, pytorch-kinematics or OMPL)
_LAZY = {
    **dict.fromkeys(["joint_positions", "dh_joint_positions", "check_configurations"], "_kinematics"),
    **dict.fromkeys(["ArmCollisionChecker", "MotionResult", "PLANNERS", "plan_motion", "plan_scene_motion",
                     "sample_configuration", "interpolate_waypoints"], "_motion"),
    **dict.fromkeys(["SkeletonSet", "SkeletonSource", "PlannedArmSource", "build_source_dataset",
                     "default_cache_dir"], "_source"),
    **dict.fromkeys(["TransferConfig", "TransferPlatform", "Hypotheses", "output_to_world", "relay_loss",
                     "hypotheses_loss"], "model"),
    **dict.fromkeys(["LoRALinear", "inject_lora", "lora_modules", "merge_lora", "unmerge_lora",
                     "mark_adaptation_trainable", "count_parameters", "use_python_path"], "_lora"),
    **dict.fromkeys(["save_checkpoint", "load_checkpoint", "read_checkpoint_info"], "_checkpoint"),
    **dict.fromkeys(["TEACHER_KINDS", "Teacher", "TeacherSettings", "build_teachers", "solve_teacher"], "_teachers"),
    **dict.fromkeys(["STAGES", "TrainSettings", "run_stage", "train_model", "task_rmse", "teacher_samples",
                     "teacher_log_ratio"], "_training"),
    **dict.fromkeys(["TransformerWarmStart", "DEFAULT_CHECKPOINT", "SOURCE_LIBRARY", "load_source_library"],
                    "_provider"),
}


def __getattr__(name: str):
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'arm2air_learn' has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{module}", __name__), name)
    globals()[name] = value
    return value


def default_aligned_start() -> AlignedPriorStart:
    """The aligned-prior warm start over the shipped source-skeleton library."""
    return __getattr__("load_source_library")()


def default_learned_start():
    """The learned warm start from the shipped default checkpoint."""
    return __getattr__("TransformerWarmStart").from_checkpoint()


__all__ = [
    "AlignedPriorStart", "align_many", "align_skeleton", "normalise_many", "normalise_skeleton", "query_skeleton",
    "resample_polyline", "stack_skeletons", "SCENE_KINDS", "ArmScene", "generate_arm_scene", "scene_point_cloud",
    "ARMS", "ArmSpec", "arm_names", "arm_urdf", "load_arm", "urdf_path", "write_urdfs", "EXTRA_FIELDS",
    "GLOBAL_DIM", "N_POINTS", "SCENE_FIELDS", "TaskBatch", "TaskFeatures", "TaskInput", "box_point_cloud",
    "collate", "features_from_scenario", "mirrored", "scene_features", "task_from_boxes", "task_from_scenario", "to_output",
    "to_world", "default_aligned_start", "default_learned_start", *_LAZY,
]
