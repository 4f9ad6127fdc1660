"""Cracks in any direction: [[crack]] segments and initiation, the tip search ahead of the
tip, the energy released by several tips, coalescence events and the result's crack paths."""

import math

import numpy as np
import pytest

from demfat.calibration import calibrate
from demfat.contact import tip_state
from demfat.crackspec import CrackSpec, apply_cracks
from demfat.random_packing import random_packing
from demfat.solvers import make_solver
from demfat.specimen import outline, plate

D = 1e-3


@pytest.fixture(scope="module")
def inclined():
    """A 24 x 24 mm random plate (d = 1 mm) with a centre crack of half-length 4 mm at 45
    degrees, tips at both ends."""
    pk, _ = random_packing(0.024, 0.024, D, 1.5, 3, 0.15)
    cal = calibrate(pk, "random", 1.0, 10e9, 0.2, None, None)
    x0, y0, x1, y1 = outline(pk)
    sp = plate(pk, x1 - x0, y1 - y0, 1.0, 0.004, 1e6, cal.kn, cal.ks)
    h = 0.004 / math.sqrt(2)
    c = 0.012
    return apply_cracks(sp, [CrackSpec((c - h, c - h), (c + h, c + h), 2)])


def test_released_energy_of_all_tips_is_the_structures(inclined):
    """Clapeyron with several tips in mixed mode: damaging both tips of an inclined crack at
    once releases, summed over the tips' normal and shear components, exactly the
    structure's 1/2 f . (u_1 - u_0) under the fixed load (measured 1.2e-15). The resultant
    triangles of Eq. 3-7 and Sec. 3.2 (b), whose angle theta moves with the mode mix between
    the two states, are an estimate of it: measured 1.15 % high here."""
    sp = inclined
    solver = make_solver("implicit", sp)
    tips = sp.tips
    dn0, ds0 = solver.contact_displacements(tips)
    f0, delta0, _ = tip_state(dn0, ds0, sp.kn[tips], sp.ks[tips], np.zeros(2))
    u0 = solver.displacement().copy()
    d1 = np.array([0.3, 0.55])
    solver.set_damage(tips, d1)
    dn1, ds1 = solver.contact_displacements(tips)
    f1, delta1, _ = tip_state(dn1, ds1, sp.kn[tips], sp.ks[tips], d1)
    work = 0.5 * float(np.sum(sp.load * (solver.displacement() - u0)))
    bilinear = 0.5 * float(np.sum(d1 * (sp.kn[tips] * dn0 * dn1 + sp.ks[tips] * ds0 * ds1)))
    triangles = 0.5 * float(np.sum(np.abs(delta0 * f1 - delta1 * f0)))
    assert abs(bilinear / work - 1) < 1e-9
    assert abs(triangles / work - 1) < 0.035
