"""The .osim reader against OpenSim itself (gait2392, and a copy scaled non-uniformly by OpenSim's API), and what
it refuses."""

import xml.etree.ElementTree as ET

import numpy as np
import pytest
from scipy.interpolate import CubicSpline

from posturemap.muscles.gait2392_check import DEFAULT_GAIT2392_OSIM, opensim_available
from posturemap.muscles.osim_import import (OsimImportError, natural_cubic_spline, read_osim, simm_spline,
                                            simm_spline_value)
from posturemap.muscles.osim_reference import check_file

OSIM = DEFAULT_GAIT2392_OSIM
needs_file = pytest.mark.skipif(not OSIM.exists(), reason=f"{OSIM} is not on this machine")
_OK, _WHY = opensim_available()
needs_opensim = pytest.mark.skipif(not _OK, reason=f"OpenSim cannot be imported: {_WHY}")

# non-uniform factors per body (x, y, z), different on the two sides
SCALE = {"pelvis": (1.1, 0.95, 1.2), "femur_r": (1.1, 1.2, 0.9), "femur_l": (1.05, 1.15, 1.0),
         "tibia_r": (0.9, 1.1, 1.2), "tibia_l": (0.95, 1.08, 1.1), "talus_r": (1.1, 1.0, 0.9),
         "calcn_r": (1.1, 1.0, 0.9), "toes_r": (1.1, 1.0, 0.9), "torso": (0.9, 1.1, 1.05)}


def _within_targets(a):
    assert a.postures == 10 and a.muscles == 92
    assert a.com_m < 1e-3, a                       # issue 34: whole-body CoM within 1 mm of OpenSim's
    assert a.length_m < 1e-3, a                    # each muscle's length within 1 mm
    assert a.moment_arm_m < 2e-3, a                # moment arms within 2 mm
    assert a.mass_kg == 0 and a.mass_center_m == 0 and a.inertia_kg_m2 == 0
    assert a.muscle_parameters == 0                # equal to the file's
    # measured: OpenSim's own arithmetic (SimmSpline as OpenSim evaluates it); the moment arms by differences
    assert a.com_m < 1e-9 and a.length_m < 1e-9 and a.moment_arm_m < 1e-6, a


@needs_file
@needs_opensim
def test_gait2392_agrees_with_opensim():
    _within_targets(check_file(OSIM))


@needs_file
@needs_opensim
def test_a_copy_scaled_by_opensim_agrees_with_opensim(tmp_path):
    scaled = tmp_path / "scaled.osim"
    _within_targets(check_file(OSIM, scale=SCALE, scaled_path=scaled))
    a, b = read_osim(OSIM), read_osim(scaled)
    # the scaling reached what the reader reads: the femur's centre of mass and the knee's spline translations
    np.testing.assert_allclose(b.bodies["femur_r"].mass_center, a.bodies["femur_r"].mass_center * SCALE["femur_r"],
                               rtol=1e-9)
    assert np.linalg.norm(b.center_of_mass() - a.center_of_mass()) > 5e-3


@needs_file
def test_unsupported_elements_are_refused_by_name(tmp_path):
    tree = ET.parse(OSIM)
    model = tree.getroot().find("Model")
    joint = next(j for j in model.find("JointSet/objects") if j.get("name") == "mtp_r")
    joint.tag = "UniversalJoint"
    muscle = next(m for m in model.find("ForceSet/objects") if m.get("name") == "glut_max1_r")
    wraps = muscle.find("GeometryPath/PathWrapSet/objects")
    wrap = ET.SubElement(wraps, "PathWrap", name="gmax1_wrap")
    ET.SubElement(wrap, "wrap_object").text = "Gmax1_at_pelvis_r"
    bad = tmp_path / "bad.osim"
    tree.write(bad)
    with pytest.raises(OsimImportError, match=r"UniversalJoint mtp_r: joint type not supported.*"
                                              r"wrap object Gmax1_at_pelvis_r on glut_max1_r"):
        read_osim(bad)
    listed = read_osim(bad, allow_unsupported=True).unsupported()
    assert len(listed) == 2
    assert read_osim(OSIM).unsupported() == []            # gait2392 itself: every element represented


def test_not_an_opensim_4_file_is_refused(tmp_path):
    old = tmp_path / "old.osim"
    old.write_text('<OpenSimDocument Version="30000"><Model name="m"/></OpenSimDocument>')
    with pytest.raises(OsimImportError, match="not an OpenSim 4 model"):
        read_osim(old)
    (tmp_path / "junk.osim").write_text("not xml")
    with pytest.raises(OsimImportError, match="not a readable OpenSim model"):
        read_osim(tmp_path / "junk.osim")


def test_natural_cubic_spline_and_its_linear_ends():
    x = np.array([-2.0, -1.2, -0.5, 0.0, 0.3])
    y = np.array([0.01, 0.03, 0.02, 0.0, -0.004])
    ref = CubicSpline(x, y, bc_type="natural")
    for v in np.linspace(-2.0, 0.3, 17):
        assert natural_cubic_spline(x, y, v) == pytest.approx(float(ref(v)), abs=1e-12)
    assert natural_cubic_spline(x, y, 0.5) == pytest.approx(y[-1] + 0.2 * float(ref(0.3, 1)), abs=1e-12)
    assert natural_cubic_spline(x, y, -2.5) == pytest.approx(y[0] - 0.5 * float(ref(-2.0, 1)), abs=1e-12)


def test_simm_spline_interpolates_smoothly_and_extends_linearly():
    x = np.array([-2.0944, -1.5708, -1.0472, -0.5236, 0.0, 0.1745])
    y = np.array([-0.0032, 0.00179, 0.00411, 0.0041, 0.00212, 0.001])
    co = simm_spline(x, y)
    np.testing.assert_allclose([simm_spline_value(co, v) for v in x], y, atol=1e-15)
    h = 1e-7
    for k in x[1:-1]:                       # C1 (and C2) at the inner knots
        left = (simm_spline_value(co, k) - simm_spline_value(co, k - h)) / h
        right = (simm_spline_value(co, k + h) - simm_spline_value(co, k)) / h
        assert left == pytest.approx(right, abs=1e-5)
    slope = (simm_spline_value(co, x[-1]) - simm_spline_value(co, x[-1] - h)) / h
    assert simm_spline_value(co, x[-1] + 0.5) == pytest.approx(y[-1] + 0.5 * slope, abs=1e-6)
    line = simm_spline([0.0, 2.0], [1.0, 5.0])
    assert simm_spline_value(line, 1.0) == 3.0 and simm_spline_value(line, -1.0) == -1.0
    with pytest.raises(OsimImportError, match="increasing"):
        simm_spline([0.0, 0.0, 1.0], [1.0, 2.0, 3.0])
