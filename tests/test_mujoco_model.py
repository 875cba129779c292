"""The MJCF model: it loads in plain MuJoCo, has the spec's geometry, the
named parts the rig needs, Ackermann steering that matches the geometry, and
is found as package data by an installed package."""

from __future__ import annotations

import copy
import os
import re
import subprocess
import sys
import zipfile
from pathlib import Path

import mujoco
import numpy as np
import pytest

from icarl.errors import UserError
from icarl.robot import InitialConditions
from sim.truck_physics import (METRE_PER_INCH, REQUIRED, ModelError, TruckPhysics, load_model, missing_names,
                               packaged_model)

from cli_helpers import source_copy

ROOT = Path(__file__).resolve().parent.parent
XML = ROOT / "models" / "truck_trailer.xml"


def test_plain_mujoco_loads_the_committed_xml_and_the_package_uses_it():
    model = mujoco.MjModel.from_xml_path(str(XML))
    assert packaged_model().resolve() == XML.resolve()
    assert missing_names(model) == []
    counts = {"joint": model.njnt, "actuator": model.nu, "sensor": model.nsensor, "site": model.nsite,
              "body": model.nbody, "geom": model.ngeom, "tendon": model.ntendon, "equality": model.neq}
    for kind, count in counts.items():
        obj = getattr(mujoco.mjtObj, f"mjOBJ_{kind.upper()}")
        for i in range(1 if kind == "body" else 0, count):  # body 0 is the world
            assert mujoco.mj_id2name(model, obj, i), f"unnamed {kind} {i}"


def test_geometry_is_the_spec_truck_and_trailer():
    model = load_model()
    pos = {name: model.body(name).pos for name in ("steering_link", "rear_left_wheel", "rear_right_wheel")}
    assert pos["steering_link"][0] / METRE_PER_INCH == pytest.approx(7.0)  # wheelbase
    site = model.site("trailer_reference").pos
    assert np.linalg.norm(site) / METRE_PER_INCH == pytest.approx(11.0)  # hitch to trailer axle
    assert np.allclose(model.site("hitch").pos, 0.0)  # hitch on the truck's rear-axle midpoint
    assert model.body("trailer_left_wheel").pos[0] == pytest.approx(site[0])
    assert model.actuator_actrange[model.actuator("steering").id] == pytest.approx(np.radians([-45, 45]), abs=1e-6)
    assert model.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC and model.opt.impratio > 1
    assert model.jnt_type[model.joint("hitch").id] == mujoco.mjtJoint.mjJNT_HINGE
    assert model.body_mocapid[model.body("goal").id] >= 0
    total = sum(model.body_mass)
    assert 0.5 < total < 2.0, total  # a small robot, in kg


def test_ackermann_polynomials_match_the_model_geometry():
    """Each knuckle angle follows cot(delta) = cot(phi) -+ track / (2 wheelbase)."""
    model = load_model()
    wheelbase = model.body("front_left_knuckle").pos[0]
    half_track = model.body("front_left_knuckle").pos[1]
    phi = np.radians(np.linspace(-45, 45, 181))
    for name, sign in (("ackermann_left", 1.0), ("ackermann_right", -1.0)):
        coef = model.eq_data[model.equality(name).id][:5]
        delta = sum(c * phi**k for k, c in enumerate(coef))
        exact = np.arctan2(wheelbase * np.tan(phi), wheelbase - sign * half_track * np.tan(phi))
        assert np.degrees(np.abs(delta - exact)).max() < 0.25


def test_missing_and_malformed_models_are_named(tmp_path):
    with pytest.raises(ModelError, match="not found"):
        load_model(tmp_path / "none.xml")
    bad = tmp_path / "bad.xml"
    bad.write_text("<mujoco><worldbody><body></mujoco>")
    with pytest.raises(ModelError, match="cannot load MuJoCo model"):
        load_model(bad)
    stripped = tmp_path / "stripped.xml"
    text = XML.read_text().replace('<jointpos name="hitch_angle" joint="hitch"/>', "")
    text = text.replace('name="trailer_reference"', 'name="rear"').replace("trailer_reference", "rear")
    stripped.write_text(text)
    with pytest.raises(ModelError, match="sensor 'hitch_angle'.*site 'trailer_reference'"):
        load_model(stripped)
    assert issubclass(ModelError, UserError)
    with pytest.raises(ModelError, match="timestep must be positive"):
        load_model("", timestep=0.0)
    position = tmp_path / "position.xml"  # a servo with no activation holds no setpoint to ramp
    text = XML.read_text()
    start = text.index('<intvelocity name="steering"')
    position.write_text(text[:start] + '<position name="steering" joint="steering" kp="2"/>'
                        + text[text.index("/>", start) + 2:])
    with pytest.raises(ModelError, match="actuator 'steering' must be an integrator"):
        load_model(position)
    fixed_goal = tmp_path / "fixed_goal.xml"  # the rig moves the goal to each trial's: set_goal needs a mocap body
    assert XML.read_text().count('<body name="goal" mocap="true"') == 1
    fixed_goal.write_text(XML.read_text().replace('<body name="goal" mocap="true"', '<body name="goal"'))
    with pytest.raises(ModelError, match="body 'goal' must be a mocap body"):
        load_model(fixed_goal)
    assert set(REQUIRED) >= {"joint", "sensor", "site"}


@pytest.mark.parametrize("ours,theirs,problem", [
    ('<framepos name="goal_pos" objtype="site" objname="goal"/>',
     '<framequat name="goal_pos" objtype="site" objname="goal"/>',
     "sensor 'goal_pos' is a framequat of site 'goal', where the rig reads a framepos of site 'goal'"),
    ('<jointpos name="hitch_angle" joint="hitch"/>', '<framepos name="hitch_angle" objtype="site" objname="hitch"/>',
     "sensor 'hitch_angle' is a framepos of site 'hitch', where the rig reads a jointpos of joint 'hitch'"),
    ('<jointpos name="hitch_angle" joint="hitch"/>', '<jointpos name="hitch_angle" joint="steering"/>',
     "sensor 'hitch_angle' is a jointpos of joint 'steering', where the rig reads a jointpos of joint 'hitch'"),
    ('<framexaxis name="trailer_xaxis" objtype="site" objname="trailer_reference"/>',
     '<framezaxis name="trailer_xaxis" objtype="site" objname="trailer_reference"/>',
     "sensor 'trailer_xaxis' is a framezaxis of site 'trailer_reference', where the rig reads a framexaxis"),
    ('<framepos name="goal_pos" objtype="site" objname="goal"/>',
     '<framepos name="goal_pos" objtype="site" objname="goal" reftype="site" refname="hitch"/>',
     "sensor 'goal_pos' is measured in the frame of another object, where the rig reads world frames"),
])
def test_a_required_sensor_wired_otherwise_is_refused(tmp_path, ours, theirs, problem):
    """Each loaded, and the rig read a goal angle of pi, or the hitch site's
    x position as the hitch angle: wrong readings, no error."""
    model = tmp_path / "miswired.xml"
    assert XML.read_text().count(ours) == 1
    model.write_text(XML.read_text().replace(ours, theirs))
    with pytest.raises(ModelError, match=re.escape(problem)):
        load_model(model)


def test_a_model_path_that_is_no_file_says_what_it_is(tmp_path):
    (tmp_path / "dir.xml").mkdir()
    with pytest.raises(ModelError, match=re.escape(f"MuJoCo model {tmp_path / 'dir.xml'} is a directory, not a model")):
        load_model(tmp_path / "dir.xml")
    with pytest.raises(ModelError, match="cannot read MuJoCo model .*: File name too long"):
        load_model(tmp_path / ("a" * 300 + ".xml"))


@pytest.mark.parametrize("sensor,named", [
    ('<tendonpos name="spin" tendon="rear_differential"/>', "'spin' (tendonpos)"),
    ('<framepos name="eye" objtype="camera" objname="chase"/>', "'eye' (framepos)"),
    ('<framepos name="seen" objtype="site" objname="goal" reftype="camera" refname="chase"/>', "'seen' (framepos)"),
    ('<subtreecom name="com" body="truck"/>', "'com' (subtreecom)"),
])
def test_a_sensor_that_kinematics_leaves_stale_is_refused(tmp_path, sensor, named):
    """The rig refreshes sensors after a step by kinematics alone: these
    position-stage sensors would then read the state before the step."""
    model = tmp_path / "extra.xml"
    model.write_text(XML.read_text().replace("</sensor>", f"  {sensor}\n  </sensor>"))
    with pytest.raises(ModelError, match=re.escape(f"sensor {named} would read one physics step late")):
        load_model(model)


def test_the_sensors_kinematics_refreshes_are_accepted(tmp_path):
    model = tmp_path / "extra.xml"
    model.write_text(XML.read_text().replace("</sensor>", '  <framequat name="q" objtype="body" objname="trailer"/>\n'
                                             '  <framezaxis name="z" objtype="geom" objname="rear_left_wheel" '
                                             'reftype="site" refname="hitch"/>\n  </sensor>'))
    physics = TruckPhysics.load(model)
    assert physics.model.nsensor == load_model().nsensor + 2
    physics.place(InitialConditions(0.2, 0.3), 72.0, settle_time=0.1, speed=-5.0)
    physics.set_steering(0.5)
    physics.step(10)
    full = copy.copy(physics.data.ptr)
    mujoco.mj_forward(physics.model.ptr, full)
    assert np.array_equal(full.sensordata, physics.data.sensordata)


def test_an_installed_wheel_finds_the_model_outside_the_checkout(tmp_path):
    wheel_dir, site = tmp_path / "wheel", tmp_path / "site"
    env = dict(os.environ)
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q",
                    "-w", str(wheel_dir), str(source_copy(tmp_path))], check=True, env=env, capture_output=True)
    (wheel,) = wheel_dir.glob("*.whl")
    assert "sim/models/truck_trailer.xml" in zipfile.ZipFile(wheel).namelist()
    subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "-q", "--target", str(site), str(wheel)],
                   check=True, env=env, capture_output=True)
    probe = ("import sim.truck_physics as t, mujoco; p = t.packaged_model(); "
             "mujoco.MjModel.from_xml_path(str(p)); print(p)")
    out = subprocess.run([sys.executable, "-I", "-c", f"import sys; sys.path.insert(0, {str(site)!r}); {probe}"],
                         cwd=tmp_path, check=True, capture_output=True, text=True).stdout.strip()
    assert Path(out).resolve() == (site / "sim" / "models" / "truck_trailer.xml").resolve()


def test_the_packaged_model_is_reached_by_its_dotted_name_from_a_checkout():
    """A checkout loads ``models/`` as ``sim.models`` (an install puts it
    there); ``import sim.models`` then gave a module that ``sim.models`` did
    not name."""
    code = "import sim.models; print(sim.models.path('truck_trailer.xml'))"
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          cwd=Path(__file__).resolve().parent.parent)
    assert done.returncode == 0, done.stderr
    assert Path(done.stdout.strip()).is_file() and done.stdout.strip().endswith("truck_trailer.xml")
