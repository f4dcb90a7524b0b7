"""Invariants of the MJCF vehicle files (models/mjcf/): load, names, masses, gains, signs."""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET

import mujoco
import numpy as np
import pytest

from finsim import hydro
from finsim.paths import MJCF_DIR

MODELS = ("uuv.xml", "uuv_free.xml", "scene.xml", "scene_free.xml", "tank_rig.xml")
FRAGMENTS = ("uuv_common.xml", "uuv_body.xml", "uuv_materials.xml", "water.xml", "target.xml")
RHO = 1000.0  # water density, kg/m^3
HULL_A, HULL_B = 0.30, 0.075  # spheroid semi-axes, m (README.md)


def load(name):
    m = mujoco.MjModel.from_xml_path(str(MJCF_DIR / name))
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, m.key("neutral").id)
    mujoco.mj_forward(m, d)
    return m, d


def full_mass(m, d):
    mass = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, mass)
    return mass


def test_every_xml_is_a_model_or_an_included_fragment():
    on_disk = {p.name for p in MJCF_DIR.glob("*.xml")}
    assert on_disk == set(MODELS) | set(FRAGMENTS)
    included = set()
    for p in MJCF_DIR.glob("*.xml"):
        included |= {e.get("file") for e in ET.parse(p).iter("include")}
    assert set(FRAGMENTS) <= included


def test_compiler_is_radian_with_autolimits():
    c = ET.parse(MJCF_DIR / "uuv_common.xml").find("compiler")
    assert c.get("angle") == "radian" and c.get("autolimits") == "true"
    for name in MODELS:  # every model reaches the compiler through uuv_common.xml
        text = (MJCF_DIR / name).read_text()
        assert "uuv_common.xml" in text or "uuv.xml" in text or "uuv_free.xml" in text


@pytest.mark.parametrize("name", MODELS)
def test_loads_and_everything_is_named(name):
    m, _ = load(name)
    kinds = [(mujoco.mjtObj.mjOBJ_BODY, m.nbody), (mujoco.mjtObj.mjOBJ_JOINT, m.njnt),
             (mujoco.mjtObj.mjOBJ_ACTUATOR, m.nu), (mujoco.mjtObj.mjOBJ_SITE, m.nsite),
             (mujoco.mjtObj.mjOBJ_SENSOR, m.nsensor), (mujoco.mjtObj.mjOBJ_GEOM, m.ngeom),
             (mujoco.mjtObj.mjOBJ_CAMERA, m.ncam), (mujoco.mjtObj.mjOBJ_LIGHT, m.nlight)]
    for kind, count in kinds:
        start = 1 if kind == mujoco.mjtObj.mjOBJ_BODY else 0  # body 0 is the world
        for i in range(start, count):
            assert mujoco.mj_id2name(m, kind, i), f"{name}: unnamed {kind.name} {i}"
    assert m.key("neutral").id >= 0
    for a in ("stroke_left", "pitch_left", "stroke_right", "pitch_right", "thrust_left", "thrust_right"):
        assert m.actuator(a).id >= 0
    for s in ("thrust_left", "thrust_right"):
        assert m.site(s).id >= 0


@pytest.mark.parametrize("name", MODELS)
def test_one_second_of_random_actuation_is_clean(name):
    m, d = load(name)
    rng = np.random.default_rng(1)
    lo, hi = m.actuator_ctrlrange[:, 0], m.actuator_ctrlrange[:, 1]
    n = int(round(1.0 / m.opt.timestep))
    for k in range(n):
        if k % 25 == 0:  # a new random set point every 50 ms
            d.ctrl[:] = rng.uniform(lo, hi)
        mujoco.mj_step(m, d)
    assert sum(w.number for w in d.warning) == 0
    assert np.all(np.isfinite(d.qpos)) and np.all(np.isfinite(d.qvel))
    assert np.all(np.isfinite(d.sensordata))


def _spheroid_surge_added_mass_coefficient(a, b):
    """Lamb (1932) section 373: k1 = alpha0 / (2 - alpha0) for a prolate spheroid."""
    e = math.sqrt(1.0 - (b / a) ** 2)
    alpha0 = 2.0 * (1.0 - e * e) / e ** 3 * (0.5 * math.log((1 + e) / (1 - e)) - e)
    return alpha0 / (2.0 - alpha0)


@pytest.mark.parametrize("name", ("uuv.xml", "uuv_free.xml"))
def test_effective_surge_mass_matches_closed_form(name):
    m, d = load(name)
    v_hull = 4.0 / 3.0 * math.pi * HULL_A * HULL_B * HULL_B
    fin = hydro.DEFAULT_FIN
    v_parts = (v_hull  # hull
               + 2 * fin.span_m * fin.chord_m * 0.004  # two fin plates, 4 mm thick
               + 2 * math.pi * 0.008 ** 2 * 0.012)  # two servo horns
    k1 = _spheroid_surge_added_mass_coefficient(HULL_A, HULL_B)
    assert k1 == pytest.approx(0.0816, abs=5e-4)  # L/D = 4
    added = k1 * RHO * v_hull
    assert m.dof_armature[m.joint("hull_surge").dofadr[0]] == pytest.approx(added, rel=1e-3)
    expected = RHO * v_parts + added
    i = m.joint("hull_surge").dofadr[0]
    assert full_mass(m, d)[i, i] == pytest.approx(expected, rel=1e-3)
    # Neutral buoyancy: every body's mass is the water its geoms displace.
    assert m.body_subtreemass[m.body("hull").id] == pytest.approx(RHO * v_parts, rel=1e-9)


def test_fins_are_decoupled_from_surge_at_any_pose():
    m, d = load("uuv.xml")
    rng = np.random.default_rng(2)
    i = m.joint("hull_surge").dofadr[0]
    fins = [m.joint(j).dofadr[0] for j in ("stroke_left", "pitch_left", "stroke_right", "pitch_right")]
    for _ in range(5):
        d.qpos[[m.joint(j).qposadr[0] for j in ("stroke_left", "pitch_left", "stroke_right",
                                                 "pitch_right")]] = rng.uniform(-1.2, 1.2, 4)
        mujoco.mj_forward(m, d)
        mass = full_mass(m, d)
        assert np.abs(mass[i, fins]).max() < 1e-15 * mass[i, i]


def test_fin_geometry_matches_hydro_default_fin():
    m, _ = load("uuv.xml")
    fin = hydro.DEFAULT_FIN
    for side, sgn in (("left", 1), ("right", -1)):
        assert m.body(f"fin_{side}").pos == pytest.approx([0, sgn * fin.root_offset_m, 0])
        for kind in ("collision", "visual"):
            g = m.geom(f"fin_{side}_{kind}")
            assert g.size[:2] == pytest.approx([fin.chord_m / 2, fin.span_m / 2])
            # centred on the pitch axis: the axis is pitch_axis_chord_frac behind the LE (+x)
            x_centre = (fin.pitch_axis_chord_frac - 0.5) * fin.chord_m
            assert g.pos == pytest.approx([x_centre, sgn * fin.span_m / 2, 0])
        assert m.site(f"thrust_{side}").pos == pytest.approx([0, sgn * fin.root_offset_m, 0])


def test_servo_gains_are_critically_damped_at_25_hz():
    m, d = load("uuv.xml")
    mass = full_mass(m, d)
    for a in ("stroke_left", "pitch_left", "stroke_right", "pitch_right"):
        i = m.joint(a).dofadr[0]
        kp = m.actuator(a).gainprm[0]
        kv = -m.actuator(a).biasprm[2]
        inertia = mass[i, i]
        assert math.sqrt(kp / inertia) / (2 * math.pi) == pytest.approx(25.0, rel=0.01)
        assert kv == pytest.approx(2.0 * math.sqrt(kp * inertia), rel=1e-6)


def test_sign_conventions_of_stroke_and_pitch():
    m, d = load("uuv.xml")
    q = {j: m.joint(j).qposadr[0] for j in ("stroke_left", "pitch_left", "stroke_right", "pitch_right")}
    d.qpos[q["stroke_left"]] = d.qpos[q["stroke_right"]] = 0.3
    mujoco.mj_forward(m, d)
    assert d.site("fin_left_tip").xpos[2] > 0 and d.site("fin_right_tip").xpos[2] > 0  # tip up
    assert d.site("fin_left_tip").xpos[1] > 0 > d.site("fin_right_tip").xpos[1]
    d.qpos[:] = 0
    theta = 0.4
    d.qpos[q["pitch_left"]] = d.qpos[q["pitch_right"]] = theta
    mujoco.mj_forward(m, d)
    for side in ("left", "right"):
        # plate normal (sin theta, 0, cos theta); leading edge (+x) turned down
        normal = d.body(f"fin_{side}_blade").xmat.reshape(3, 3)[:, 2]
        assert normal == pytest.approx([math.sin(theta), 0, math.cos(theta)])
        assert d.geom(f"fin_{side}_leading_edge").xpos[2] < 0


def test_thrust_sites_push_the_hull_forward():
    m, d = load("uuv.xml")
    d.ctrl[m.actuator("thrust_left").id] = 0.3
    d.ctrl[m.actuator("thrust_right").id] = 0.2
    mujoco.mj_forward(m, d)
    assert d.qfrc_actuator[m.joint("hull_surge").dofadr[0]] == pytest.approx(0.5)


def test_neutral_buoyancy_free_vehicle_stays_put():
    m, d = load("uuv_free.xml")
    assert np.linalg.norm(m.opt.gravity) == pytest.approx(9.81)
    for _ in range(500):
        mujoco.mj_step(m, d)
    assert np.abs(d.body("hull").xpos).max() < 1e-9


def test_tank_rig_load_cell_reads_minus_the_applied_load():
    m, d = load("tank_rig.xml")
    assert m.nv == 4  # only the fins move: the hull is clamped
    wrench = np.array([1.2, 0.0, -0.3, 0.0, 0.05, 0.0])
    d.xfrc_applied[m.body("hull").id] = wrench
    mujoco.mj_forward(m, d)
    assert d.sensor("load_cell_force").data == pytest.approx(-wrench[:3])
    assert d.sensor("load_cell_torque").data == pytest.approx(-wrench[3:])
