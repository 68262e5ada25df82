"""URDF text for a planar 2-link arm, generated from :class:`~ulpes_sim.arm_model.ArmParams`.

The robot: a fixed base at the shoulder, ``upper_arm`` on a ``shoulder`` joint, ``forearm`` on an
``elbow`` joint at (l1, 0, 0) of the upper arm; both joints are ``continuous`` (revolute without
limits) about +z, so pybullet's sign convention is the analytic model's (θ counter-clockwise).

* Inertials: mass at (lc, 0, 0) of the link frame, izz = the COM inertia about z. ixx and iyy are
  set equal to izz: with every joint about z and a fixed base the angular velocity is always along
  z, so they cannot affect the motion (ω × Iω = 0); equal values keep the tensor physical.
* No ``<collision>`` elements: the exoskeleton and patient arms overlap in space and must not
  collide (and pybullet then has no contacts to solve).
* ``<visual>`` boxes only when asked (for the GUI); they never touch the physics.
* Reflected actuator inertia is *not* in the URDF (pybullet has no joint armature); the plant adds
  it in joint space (see ``plant_model``).

Load with ``flags=p.URDF_USE_INERTIA_FROM_FILE`` (otherwise pybullet recomputes inertia from
collision shapes) and ``useFixedBase=True``.
"""
from __future__ import annotations

import os
import tempfile
from contextlib import contextmanager

from .arm_model import ArmParams, LinkParams


def _g(x: float) -> str:
    return repr(float(x))  # round-trip exact: pybullet parses the same double back


def _link(name: str, link: LinkParams, rgba: str | None, z_visual: float) -> str:
    i = _g(link.inertia)
    visual = ""
    if rgba is not None:
        visual = (
            f'    <visual><origin xyz="{_g(link.length / 2)} 0 {_g(z_visual)}"/>'
            f'<geometry><box size="{_g(link.length)} 0.03 0.02"/></geometry>'
            f'<material name="{name}_mat"><color rgba="{rgba}"/></material></visual>\n')
    return (
        f'  <link name="{name}">\n'
        f'    <inertial><origin xyz="{_g(link.com)} 0 0"/><mass value="{_g(link.mass)}"/>'
        f'<inertia ixx="{i}" iyy="{i}" izz="{i}" ixy="0" ixz="0" iyz="0"/></inertial>\n'
        f'{visual}'
        f'  </link>\n')


def _chain(prefix: str, arm: ArmParams, rgba: str | None, z_visual: float) -> str:
    """Links and joints of one arm hanging from ``base``, names prefixed by ``prefix``."""
    return (
        _link(f"{prefix}upper_arm", arm.upper, rgba, z_visual)
        + _link(f"{prefix}forearm", arm.fore, rgba, z_visual)
        + f'  <joint name="{prefix}shoulder" type="continuous"><parent link="base"/>'
          f'<child link="{prefix}upper_arm"/><origin xyz="0 0 0"/><axis xyz="0 0 1"/></joint>\n'
        + f'  <joint name="{prefix}elbow" type="continuous"><parent link="{prefix}upper_arm"/>'
          f'<child link="{prefix}forearm"/><origin xyz="{_g(arm.upper.length)} 0 0"/>'
          '<axis xyz="0 0 1"/></joint>\n')


def _robot(name: str, chains: str) -> str:
    return (
        f'<?xml version="1.0"?>\n<robot name="{name}">\n'
        # A massless fixed base: with useFixedBase its inertia is never used.
        '  <link name="base"><inertial><mass value="0"/>'
        '<inertia ixx="0" iyy="0" izz="0" ixy="0" ixz="0" iyz="0"/></inertial></link>\n'
        + chains + '</robot>\n')


def arm_urdf(name: str, arm: ArmParams, rgba: str | None = None, z_visual: float = 0.0) -> str:
    """URDF text of the arm. ``rgba`` ("r g b a") adds visual boxes, lifted ``z_visual`` m so two
    overlapping arms can be told apart in the GUI; None gives a physics-only model."""
    return _robot(name, _chain("", arm, rgba, z_visual))


def arms_urdf(name: str, arms) -> str:
    """URDF text of several arms on one fixed base: ``arms`` is a sequence of (prefix, ArmParams,
    rgba, z_visual), each arm's links and joints named ``<prefix>_upper_arm``,
    ``<prefix>_shoulder``, .... pybullet numbers the joints in this order, two per arm.

    With a fixed base the arms do not interact (the base takes every reaction), so one body of
    several arms moves exactly, bit for bit, as the arms loaded one by one; it is cheaper to step,
    command and read (one call per substep instead of one per arm)."""
    return _robot(name, "".join(_chain(f"{prefix}_", arm, rgba, z)
                                for prefix, arm, rgba, z in arms))


@contextmanager
def temporary_urdf(text: str):
    """Write URDF ``text`` to a temporary file, yield its path, delete it afterwards
    (pybullet's loadURDF reads only from files)."""
    fd, path = tempfile.mkstemp(prefix="ulpes_arm_", suffix=".urdf")
    try:
        with os.fdopen(fd, "w") as f:
            f.write(text)
        yield path
    finally:
        os.unlink(path)
