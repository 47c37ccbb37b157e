from __future__ import annotations

import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "paper-curved-case2.toml"

# Offscreen rendering, where this machine has a GL backend: chosen by trying each one in a child
# process (forcetrack.render.offscreen_backend), and set before any test imports mujoco. Where
# none works MUJOCO_GL stays as it was, `import mujoco` works all the same, and the tests marked
# `render` skip and say why. Nothing else needs GL.
from forcetrack.render import INSTALL_HINT, offscreen_backend  # noqa: E402  (imports no mujoco)

RENDER_BACKEND = offscreen_backend()
if RENDER_BACKEND is not None:
    os.environ["MUJOCO_GL"] = RENDER_BACKEND
else:  # a MUJOCO_GL naming a backend that does not work here would break `import mujoco`
    os.environ.pop("MUJOCO_GL", None)
RENDER_SKIP = f"no offscreen GL backend on this machine (MuJoCo tried EGL and OSMesa): {INSTALL_HINT}"


def pytest_collection_modifyitems(config, items):
    if RENDER_BACKEND is None:
        skip = pytest.mark.skip(reason=RENDER_SKIP)
        for item in items:
            if "render" in item.keywords:
                item.add_marker(skip)


@pytest.fixture
def example_path() -> Path:
    return EXAMPLE


def flat_scenario(**sections):
    """A flat-surface scenario with sections overridden: flat_scenario(controller={"K_r": 0})."""
    from forcetrack.scenario import scenario_from_dict

    data = {"surface": {"profile": "flat", "reference_profile": "flat"}, "run": {"duration": 2.0}}
    for sec, vals in sections.items():
        data.setdefault(sec, {}).update(vals)
    return scenario_from_dict(data)


def contact_flat(controller=None, environment=None, robot=None, run=None, sensor=None, duration=2.0):
    """A flat surface told right, touching at t = 0 (start_gap = 0), spring contact, no
    quantisation: the linear regime the stability analysis models (the model as it is: the
    supervisor's command limits opened, ``study_safety``). Sections are merged over
    M_r 1, B_r 40, K_r 0.6, F_d 50 N, K_e_nominal = K_e = 5000 N/m."""
    from forcetrack.scenario import scenario_from_dict

    c = {"M_r": 1.0, "B_r": 40.0, "K_r": 0.6, "F_d": 50.0, "K_e_nominal": 5000.0}
    c.update(controller or {})
    return scenario_from_dict({
        "controller": c,
        "environment": {"contact": "spring", "K_e": 5000.0, **(environment or {})},
        "surface": {"profile": "flat", "reference_profile": "flat"},
        "robot": {"start_gap": 0.0, **(robot or {})},
        "sensor": {"resolution": 0.0, **(sensor or {})},
        "run": {"duration": duration, **(run or {})},
        "safety": study_safety(),
    })


def study_safety():
    """The [safety] section of a model study (``forcetrack.safety.STUDY_LIMITS``): the supervisor
    stays, its command limits are opened, so the model runs as the analysis sees it."""
    from forcetrack.safety import STUDY_LIMITS

    return {k.split(".", 1)[1]: v for k, v in STUDY_LIMITS.items()}


def planar_xml(actuators: str = "", degree: bool = False) -> str:
    """A 3-joint arm in the x-z plane (hinges about y), site "ee" with z pointing down at q = 0."""
    r = "-57.29578 57.29578" if degree else "-1 1"  # the same +-1 rad, in the file's units
    r2 = "-114.59156 114.59156" if degree else "-2 2"
    angle = "degree" if degree else "radian"
    return f"""<mujoco model="planar3">
  <compiler angle="{angle}"/>
  <option timestep="0.001" integrator="implicitfast"/>
  <worldbody>
    <body name="l1" pos="0 0 0.5">
      <joint name="j1" axis="0 1 0" range="{r}" armature="0.01"/>
      <geom type="capsule" fromto="0 0 0 0.3 0 0" size="0.03" mass="1"/>
      <body name="l2" pos="0.3 0 0">
        <joint name="j2" axis="0 1 0" range="{r2}" armature="0.01"/>
        <geom type="capsule" fromto="0 0 0 0.25 0 0" size="0.025" mass="0.7"/>
        <body name="l3" pos="0.25 0 0">
          <joint name="j3" axis="0 1 0" range="{r2}" armature="0.01"/>
          <geom type="capsule" fromto="0 0 0 0.1 0 0" size="0.02" mass="0.3"/>
          <site name="ee" pos="0.1 0 0" zaxis="0 0 -1"/>
          <site name="other" pos="0.05 0 0"/>
        </body>
      </body>
    </body>
  </worldbody>
  {actuators}
</mujoco>
"""
