"""Presets for MuJoCo Menagerie humanoids with 7-DOF arms: Unitree G1, Apptronik Apollo.

Both load offline from the ``[humanoid]`` extra (or ``MENAGERIE_ROOT``), from
scenes that MJX can simulate: Menagerie's ``unitree_g1/scene_mjx.xml``
(capsule feet, explicit contact pairs) and MuJoCo Playground's Apollo
feet-only scene (box soles).
"""

from __future__ import annotations

import functools

from reach_jax.humanoid.adapter import MjcfSource, from_mjcf
from reach_jax.humanoid.assets import menagerie_file, playground_file
from reach_jax.robot import HumanoidModel


def g1_source() -> MjcfSource:
    """Names of the Unitree G1 (29 DOF) in Menagerie's MJX scene."""
    arm = ("shoulder_pitch", "shoulder_roll", "shoulder_yaw", "elbow", "wrist_roll", "wrist_pitch", "wrist_yaw")
    return MjcfSource(
        path=str(menagerie_file("unitree_g1/scene_mjx.xml")),
        keyframe="home",
        root_body="pelvis",
        torso_body="torso_link",
        hip_pitch=("left_hip_pitch_joint", "right_hip_pitch_joint"),
        knee=("left_knee_joint", "right_knee_joint"),
        ankle_pitch=("left_ankle_pitch_joint", "right_ankle_pitch_joint"),
        ankle_roll=("left_ankle_roll_joint", "right_ankle_roll_joint"),
        feet=("left_foot", "right_foot"),
        arm_right=tuple(f"right_{j}_joint" for j in arm),
        arm_left=tuple(f"left_{j}_joint" for j in arm),
        palm=("right_palm", "left_palm"),
        waist=("waist_yaw_joint", "waist_roll_joint", "waist_pitch_joint"),
        hip_roll=("left_hip_roll_joint", "right_hip_roll_joint"),
    )


def apollo_source() -> MjcfSource:
    """Names of the Apptronik Apollo in MuJoCo Playground's MJX feet-only scene."""
    arm = ("shoulder_aa", "shoulder_ie", "shoulder_fe", "elbow_fe", "wrist_roll", "wrist_yaw", "wrist_pitch")
    return MjcfSource(
        path=str(playground_file("apollo/xmls/scene_mjx_feetonly_flat_terrain.xml")),
        keyframe="stand",
        root_body="base_link",
        torso_body="torso_link",
        hip_pitch=("l_hip_fe", "r_hip_fe"),
        knee=("l_knee_fe", "r_knee_fe"),
        ankle_pitch=("l_ankle_pd", "r_ankle_pd"),
        ankle_roll=("l_ankle_ie", "r_ankle_ie"),
        feet=("l_foot", "r_foot"),
        arm_right=tuple(f"r_{j}" for j in arm),
        arm_left=tuple(f"l_{j}" for j in arm),
        palm=("r_palm", "l_palm"),
        waist=("torso_yaw", "torso_roll", "torso_pitch"),
        hip_roll=("l_hip_aa", "r_hip_aa"),
        # Apollo has no palm site: the centre of the hand-plate collision box.
        extra_sites=(
            ("r_palm", "r_wrist_pitch_link", (0.0075, 0.025, -0.112)),
            ("l_palm", "l_wrist_pitch_link", (0.0075, -0.025, -0.112)),
        ),
    )


@functools.cache
def g1() -> HumanoidModel:
    """The Unitree G1's simplified model (Fig. 2), derived from its MJCF by :func:`from_mjcf`."""
    return from_mjcf(g1_source(), name="unitree_g1", waist_yaw="waist_yaw_joint")


@functools.cache
def apollo() -> HumanoidModel:
    """The Apptronik Apollo's simplified model (Fig. 2), derived from its MJCF by :func:`from_mjcf`."""
    return from_mjcf(apollo_source(), name="apptronik_apollo", waist_yaw="torso_yaw")


PRESETS = {"g1": g1, "apollo": apollo}
