"""reach_jax: batched, differentiable humanoid reaching-posture selection in JAX.

Implements Lee & Oh, "Humanoid Posture Selection for Reaching Motion and a
Cooperative Balancing Controller" (DRC-Hubo), §2: pelvis height, pitch and
yaw chosen so the shoulder-to-hand distance gives the arm a desired
manipulability with the least (weighted) pelvis displacement or energy (§2.3),
the reaching motion to it, and exact derivatives of the selected posture.
"""

from reach_jax import energy, implicit, motion
from reach_jax._util.cache import cache_dir, enable_compilation_cache
from reach_jax.arm import ArmIKOptions, arm_ik
from reach_jax.batch import select_postures, select_postures_two_hands, solve_pelvis
from reach_jax.energy import EnergyOptions, motion_energy, pelvis_torques, posture_energy
from reach_jax.errors import (
    DtypeError,
    InvalidParameterError,
    ReachJaxError,
    ShapeError,
    TableError,
    UnknownNameError,
)
from reach_jax.kinematics import arm_fk, arm_jacobian, pelvis_rotation, shoulder_position, shoulder_transform
from reach_jax.manipulability import manipulability, manipulability_from_jacobian
from reach_jax.motion import Motion, MotionOptions, reaching_motion, reaching_motions
from reach_jax.posture import constraint, energies_of_postures, energy_of_posture, kkt_residual, objective
from reach_jax.robot import ArmChain, HumanoidModel, drc_hubo
from reach_jax.selection import PostureSolution, select_posture, select_posture_two_hands, solve_pelvis_one
from reach_jax.solver import SolverOptions
from reach_jax.status import Status
from reach_jax.table import ReachTable, build_table, load_table, lookup_band, lookup_l0, reach_table, save_table

__version__ = "0.1.0"

__all__ = [
    "ArmChain",
    "ArmIKOptions",
    "DtypeError",
    "EnergyOptions",
    "HumanoidModel",
    "InvalidParameterError",
    "Motion",
    "MotionOptions",
    "PostureSolution",
    "ReachJaxError",
    "ReachTable",
    "ShapeError",
    "SolverOptions",
    "Status",
    "TableError",
    "UnknownNameError",
    "arm_fk",
    "arm_ik",
    "arm_jacobian",
    "build_table",
    "cache_dir",
    "constraint",
    "drc_hubo",
    "enable_compilation_cache",
    "energies_of_postures",
    "energy",
    "energy_of_posture",
    "implicit",
    "kkt_residual",
    "load_table",
    "lookup_band",
    "lookup_l0",
    "manipulability",
    "manipulability_from_jacobian",
    "motion",
    "motion_energy",
    "objective",
    "pelvis_rotation",
    "pelvis_torques",
    "posture_energy",
    "reaching_motion",
    "reaching_motions",
    "reach_table",
    "save_table",
    "select_posture",
    "select_posture_two_hands",
    "select_postures",
    "select_postures_two_hands",
    "shoulder_position",
    "shoulder_transform",
    "solve_pelvis",
    "solve_pelvis_one",
]
