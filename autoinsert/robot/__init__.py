"""The Titan II: nominal model, URDF, pinocchio kinematics and the joint-level robot interface."""

from .kinematics import JointLimitError, Kinematics, Pose, check_joint_vector
from .model import ModelError, NominalModel, default_model, load_model
from .urdf import Box, PayloadBody, payload_body, urdf_from_model

__all__ = [
    "Box",
    "JointLimitError",
    "Kinematics",
    "ModelError",
    "NominalModel",
    "PayloadBody",
    "Pose",
    "check_joint_vector",
    "default_model",
    "load_model",
    "payload_body",
    "urdf_from_model",
]
