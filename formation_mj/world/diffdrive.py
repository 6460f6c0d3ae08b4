"""The robot model ``models/diffdrive/``: its files and the names inside it, in one place.

Like a dm_control domain's ``.py`` beside its ``.xml``: the MJCF holds the
model (geometry, masses, actuators, limits); this module holds only the
names the Python side looks things up by, so no other module spells an MJCF
name. In a scene every name is prefixed by the robot's name and a slash
(``leader/base``, ``follower1/left_wheel``); :func:`scoped` builds it.
"""

from __future__ import annotations

from pathlib import Path

#: The robot file (no floor, no light) and the world file that includes it.
ROBOT_FILE = "diffdrive.xml"
SCENE_FILE = "scene.xml"
#: The robot's root body (planar joints x, y, z, yaw).
BASE = "base"
#: The planar joints that carry the pose x [m], y [m], φ [rad], and the vertical slide.
POSE_JOINTS: tuple[str, str, str] = ("x", "y", "yaw")
Z_JOINT = "z"
#: [left, right]: the wheel bodies, hinge joints and collision geoms share these names.
WHEELS: tuple[str, str] = ("left_wheel", "right_wheel")
#: [left, right] velocity actuators.
ACTUATORS: tuple[str, str] = ("left", "right")
#: The collision footprint: a cylinder enclosing the wheels.
BUMPER = "bumper"
#: The visual geom drawn in the robot's colour.
CHASSIS = "chassis"
#: The default class of obstacle cylinders in the world file.
OBSTACLE_CLASS = "obstacle"
#: The keyframe holding a scene's start poses.
START_KEY = "start"
#: The wheel encoders (``jointpos`` sensors), [left, right], and the yaw-rate gyro.
ENCODERS: tuple[str, str] = ("left_encoder", "right_encoder")
GYRO = "gyro"
#: The sensor sites: the gyro's frame and the planar scanner's origin.
IMU_SITE = "imu"
LIDAR_SITE = "lidar"


def scoped(robot: str, name: str) -> str:
    """A name of the robot model inside a scene: ``f"{robot}/{name}"``."""
    return f"{robot}/{name}"


def model_dir() -> Path:
    """Folder that holds ``diffdrive/``.

    Returns
    -------
    Path
        ``formation_mj/models`` when it exists (wheel install: hatchling
        force-includes the top-level ``models/`` there), else ``<repo>/models``.
    """
    package = Path(__file__).resolve().parent.parent
    packaged = package / "models"
    if (packaged / "diffdrive").is_dir():
        return packaged
    return package.parent / "models"


def robot_xml() -> Path:
    """Path of the robot MJCF, ``diffdrive/diffdrive.xml``."""
    return model_dir() / "diffdrive" / ROBOT_FILE


def scene_xml() -> Path:
    """Path of the world MJCF, ``diffdrive/scene.xml``."""
    return model_dir() / "diffdrive" / SCENE_FILE
