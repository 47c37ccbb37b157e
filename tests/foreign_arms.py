"""Arms written differently from the built-in UR5e, for the tests of arms that are not ours
(tests/test_foreign_arms.py): MJCF files written into a folder."""

from __future__ import annotations

import math
from pathlib import Path

import mujoco

SEVEN_DOF = """
<mujoco model="seven">
  <compiler angle="radian"/>
  <option timestep="0.001" integrator="implicitfast"/>
  <worldbody>
    <body name="base" pos="0 0 0">
      <geom type="cylinder" size="0.07 0.08" mass="4"/>
      <body name="l1" pos="0 0 0.16">
        <joint name="j1" type="hinge" axis="0 0 1" range="-2.9 2.9" damping="2"/>
        <geom type="capsule" fromto="0 0 0 0 0 0.2" size="0.06" mass="3"/>
        <body name="l2" pos="0 0 0.2" euler="0 0.5 0">
          <joint name="j2" type="hinge" axis="0 1 0" range="-2.0 2.0" damping="2"/>
          <geom type="capsule" fromto="0 0 0 0 0 0.21" size="0.055" mass="3"/>
          <body name="l3" pos="0 0 0.21">
            <joint name="j3" type="hinge" axis="0 0 1" range="-2.9 2.9" damping="1"/>
            <geom type="capsule" fromto="0 0 0 0 0 0.2" size="0.05" mass="2.5"/>
            <body name="l4" pos="0 0 0.2" euler="0 1.3 0">
              <joint name="j4" type="hinge" axis="0 -1 0" range="-2.0 2.0" damping="1"/>
              <geom type="capsule" fromto="0 0 0 0 0 0.2" size="0.05" mass="2"/>
              <body name="l5" pos="0 0 0.2">
                <joint name="j5" type="hinge" axis="0 0 1" range="-2.9 2.9" damping="0.5"/>
                <geom type="capsule" fromto="0 0 0 0 0 0.18" size="0.045" mass="1.5"/>
                <body name="l6" pos="0 0 0.18" euler="0 1.1 0">
                  <joint name="j6" type="hinge" axis="0 1 0" range="-2.0 2.0" damping="0.5"/>
                  <geom type="capsule" fromto="0 0 0 0 0 0.06" size="0.04" mass="1"/>
                  <body name="l7" pos="0 0 0.06">
                    <joint name="j7" type="hinge" axis="0 0 1" range="-3.0 3.0" damping="0.2"/>
                    <geom type="cylinder" size="0.04 0.01" pos="0 0 0.01" mass="0.3"/>
                    <site name="ee" pos="0 0 0.02"/>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <position name="a1" joint="j1" kp="8000" kv="200" forcerange="-300 300"/>
    <position name="a2" joint="j2" kp="8000" kv="200" forcerange="-300 300"/>
    <position name="a3" joint="j3" kp="5000" kv="100" forcerange="-150 150"/>
    <position name="a4" joint="j4" kp="5000" kv="100" forcerange="-150 150"/>
    <position name="a5" joint="j5" kp="2000" kv="20" forcerange="-60 60"/>
    <position name="a6" joint="j6" kp="2000" kv="20" forcerange="-60 60"/>
    <position name="a7" joint="j7" kp="1000" kv="10" forcerange="-30 30"/>
  </actuator>
</mujoco>
"""


#: each arm's flange site, and where its part sits (m) where the default does not suit it
SITES = {"rotated-flange": "tool_mount", "weak-actuators": "flange", "joint-zeros": "flange",
         "seven-dof": "ee", "sagging": "flange"}
POSITIONS = {"seven-dof": [0.62, 0.0, 0.35]}
UR5E_KP = (3e4, 3e4, 2e4, 5e3, 5e3, 5e3)


def write_arms(folder: Path) -> dict[str, Path]:
    """name -> MJCF file: a rotated flange site; weak position actuators (2000 / 500 N m/rad,
    150 / 28 N m, the issue's third-party model); other joint zeros; a 7-DoF arm; servos at 0.3 of
    the UR5e's stiffness (it sags 4.4 mm under the tool, most of the start gap)."""
    from forcetrack.plants.ur5e import ur5e_spec

    folder = Path(folder)
    out = {}
    # a flange site turned 90 degrees about its x axis and renamed: the tool goes on its z
    spec = ur5e_spec()
    site = spec.site("flange")
    c = math.cos(math.pi / 4)
    site.quat = [c, c, 0.0, 0.0]
    site.name = "tool_mount"
    out["rotated-flange"] = folder / "rotated.xml"
    out["rotated-flange"].write_text(spec.to_xml())
    # weak position actuators: 2000 / 500 N m/rad, torque limits 150 / 28 N m
    spec = ur5e_spec()
    for i, a in enumerate(spec.actuators):
        kp = 2000.0 if i < 3 else 500.0
        a.set_to_position(kp=kp, dampratio=1.0)
        a.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
        a.forcerange = [-150.0, 150.0] if i < 3 else [-28.0, 28.0]
    out["weak-actuators"] = folder / "weak.xml"
    out["weak-actuators"].write_text(spec.to_xml())
    # other joint zeros: each joint's reference angle moved (qpos0 = ref)
    spec = ur5e_spec()
    for j, r in zip(spec.joints, (0.3, -0.5, 0.4, 0.2, -0.3, 0.5)):
        j.ref = r
    out["joint-zeros"] = folder / "zeros.xml"
    out["joint-zeros"].write_text(spec.to_xml())
    out["seven-dof"] = folder / "seven.xml"
    out["seven-dof"].write_text(SEVEN_DOF)
    spec = ur5e_spec()
    for a, kp in zip(spec.actuators, UR5E_KP):
        a.set_to_position(kp=0.3 * kp, dampratio=1.0)
    out["sagging"] = folder / "sagging.xml"
    out["sagging"].write_text(spec.to_xml())
    return out
