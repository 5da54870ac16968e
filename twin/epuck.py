"""The e-puck's rigid body in pybullet, built from ``models.constants``.

One multibody per robot: a cylindrical chassis as the base, two wheel links on revolute
joints about the body's y axis (left wheel at +y), and two tiny frictionless skids front
and back that stop the body tipping (the real e-puck slides on its rim the same way).
Positive wheel speed drives forward.

Bullet keeps a collision margin around convex shapes, which can make a wheel roll a few
percent fast (``REFERENCE.md``). Measured here on the twin's floor (a ``GEOM_PLANE``):
the cylinder at the nominal 20.5 mm rides at axle height 20.49 mm and rolls at
omega x 20.5 mm within 0.01 % (20.0 mm rolled 2.4 % slow, 19.5 mm 4.9 % slow), so no
correction is needed on a plane; ``WHEEL_COLLISION_RADIUS_M`` is where one would go for
another floor shape. ``tests/twin`` checks the real speed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import pybullet as p

from models.constants import EPUCK

WHEEL_WIDTH_M = 0.004
# Collision radius of the wheel (see the module docstring for the measurement).
WHEEL_COLLISION_RADIUS_M = EPUCK.wheel_radius_m
CHASSIS_BOTTOM_M = 0.004  # ground clearance of the chassis
SKID_RADIUS_M = 0.002
SKID_OFFSET_X_M = 0.026
CHASSIS_MASS_KG = EPUCK.mass_kg - 0.02
WHEEL_MASS_KG = 0.01
LEFT_WHEEL, RIGHT_WHEEL = 0, 1

ROBOT_COLORS = [
    (0.85, 0.85, 0.9, 1.0), (0.95, 0.6, 0.2, 1.0), (0.3, 0.7, 0.95, 1.0), (0.9, 0.35, 0.6, 1.0),
    (0.5, 0.85, 0.4, 1.0), (0.95, 0.85, 0.3, 1.0), (0.6, 0.5, 0.9, 1.0), (0.4, 0.9, 0.85, 1.0),
]


@dataclass(frozen=True)
class EPuckBody:
    body_id: int
    client_id: int


def axle_height_m() -> float:
    return WHEEL_COLLISION_RADIUS_M


def create_epuck(client_id: int, x_m: float, y_m: float, yaw_rad: float, color_index: int = 0) -> EPuckBody:
    """Build one e-puck standing on the floor at (x, y) facing ``yaw``; return its body."""
    radius = EPUCK.body_radius_m
    axle_z = axle_height_m()
    chassis_h = EPUCK.body_height_m - CHASSIS_BOTTOM_M
    chassis_center_z = CHASSIS_BOTTOM_M + chassis_h / 2 - axle_z  # relative to the base frame
    skid_z = -axle_z + SKID_RADIUS_M + 0.0005  # skids float 0.5 mm above the floor
    color = ROBOT_COLORS[color_index % len(ROBOT_COLORS)]

    base_collision = p.createCollisionShapeArray(
        shapeTypes=[p.GEOM_CYLINDER, p.GEOM_SPHERE, p.GEOM_SPHERE],
        radii=[radius, SKID_RADIUS_M, SKID_RADIUS_M],
        lengths=[chassis_h, 0.0, 0.0],
        collisionFramePositions=[[0, 0, chassis_center_z], [SKID_OFFSET_X_M, 0, skid_z], [-SKID_OFFSET_X_M, 0, skid_z]],
        physicsClientId=client_id,
    )
    base_visual = p.createVisualShapeArray(
        shapeTypes=[p.GEOM_CYLINDER, p.GEOM_BOX],
        radii=[radius, 0.0],
        lengths=[chassis_h, 0.0],
        halfExtents=[[0, 0, 0], [0.006, 0.012, 0.004]],
        rgbaColors=[list(color), [0.1, 0.1, 0.1, 1.0]],
        visualFramePositions=[[0, 0, chassis_center_z], [radius - 0.004, 0, chassis_center_z + chassis_h / 2]],
        physicsClientId=client_id,
    )
    wheel_orientation = p.getQuaternionFromEuler([math.pi / 2, 0, 0])
    wheel_collision = p.createCollisionShape(
        p.GEOM_CYLINDER, radius=WHEEL_COLLISION_RADIUS_M, height=WHEEL_WIDTH_M,
        collisionFrameOrientation=wheel_orientation, physicsClientId=client_id,
    )
    wheel_visual = p.createVisualShape(
        p.GEOM_CYLINDER, radius=EPUCK.wheel_radius_m, length=WHEEL_WIDTH_M,
        visualFrameOrientation=wheel_orientation, rgbaColor=[0.15, 0.15, 0.15, 1.0], physicsClientId=client_id,
    )
    half_axle = EPUCK.axle_length_m / 2
    body = p.createMultiBody(
        baseMass=CHASSIS_MASS_KG,
        baseCollisionShapeIndex=base_collision,
        baseVisualShapeIndex=base_visual,
        basePosition=[x_m, y_m, axle_z],
        baseOrientation=p.getQuaternionFromEuler([0, 0, yaw_rad]),
        linkMasses=[WHEEL_MASS_KG, WHEEL_MASS_KG],
        linkCollisionShapeIndices=[wheel_collision, wheel_collision],
        linkVisualShapeIndices=[wheel_visual, wheel_visual],
        linkPositions=[[0, half_axle, 0], [0, -half_axle, 0]],
        linkOrientations=[[0, 0, 0, 1], [0, 0, 0, 1]],
        linkInertialFramePositions=[[0, 0, 0], [0, 0, 0]],
        linkInertialFrameOrientations=[[0, 0, 0, 1], [0, 0, 0, 1]],
        linkParentIndices=[0, 0],
        linkJointTypes=[p.JOINT_REVOLUTE, p.JOINT_REVOLUTE],
        linkJointAxis=[[0, 1, 0], [0, 1, 0]],
        physicsClientId=client_id,
    )
    # Skids and chassis slide freely; wheels grip. A robot never sleeps: Bullet skips
    # contacts between a sleeping body and a moved static one (a person walking into it).
    p.changeDynamics(body, -1, lateralFriction=0.0, spinningFriction=0.0, rollingFriction=0.0,
                     activationState=p.ACTIVATION_STATE_DISABLE_SLEEPING, physicsClientId=client_id)
    for wheel in (LEFT_WHEEL, RIGHT_WHEEL):
        p.changeDynamics(body, wheel, lateralFriction=1.0, spinningFriction=0.001, rollingFriction=0.0,
                         jointDamping=0.0, physicsClientId=client_id)
    # Disable the default velocity motors pybullet attaches to every joint, then set ours.
    set_wheel_targets(EPuckBody(body, client_id), 0.0, 0.0)
    return EPuckBody(body, client_id)


def set_wheel_targets(robot: EPuckBody, left_radps: float, right_radps: float, torque_nm: float | None = None) -> None:
    """Velocity-control both wheels with the motors' torque limit."""
    limit = EPUCK.max_wheel_torque_nm if torque_nm is None else torque_nm
    p.setJointMotorControlArray(
        robot.body_id, [LEFT_WHEEL, RIGHT_WHEEL], p.VELOCITY_CONTROL,
        targetVelocities=[left_radps, right_radps], forces=[limit, limit],
        physicsClientId=robot.client_id,
    )
