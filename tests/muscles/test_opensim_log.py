"""Loading a model with OpenSim writes no ``opensim.log`` beside it (the shared reference folder is read-only)."""

import shutil

import pytest

from posturemap.muscles import gait2392_check as gc

_ok, _why = gc.opensim_available()
pytestmark = [pytest.mark.skipif(not _ok, reason=f"opensim cannot be imported: {_why}"),
              pytest.mark.skipif(not gc.osim_path().exists(), reason=f"gait2392 model missing: {gc.osim_path()}")]


def test_the_gait2392_check_writes_no_opensim_log_beside_the_model(tmp_path):
    osim = tmp_path / "ref" / "gait2392.osim"
    osim.parent.mkdir()
    shutil.copyfile(gc.osim_path(), osim)
    out = gc.gait2392_side({seg: 0.4 for seg in gc.SCALED_BODIES}, ["soleus_r"], {"soleus_r": ["ankle_angle_r"]},
                           [{"ankle_angle_r": 0.0}], path=osim)
    assert len(out["lmt"]) == 1
    assert sorted(p.name for p in osim.parent.iterdir()) == ["gait2392.osim"]
