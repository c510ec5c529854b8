"""The statics in loops (pcckit.symbolic.statics, what the C is generated from) against the unrolled
graphs (pcckit.symbolic.mechanics): the same residual, Jacobians, tendon lengths, balance and disk
frames on random inputs, for 1, 2, 3 and 5 sections and two disk counts, with gravity, disk masses
and a tip load, and tendons that end in different sections."""

import numpy as np
import pytest

from pcckit.model.robot import parse_model
from pcckit.symbolic.mechanics import cosserat_statics_unrolled, disks_statics_unrolled
from pcckit.symbolic.statics import cosserat_statics, disks_statics

REL = 1e-12


def _model(n_sections: int, disks: int):
    rng = np.random.default_rng(100 * n_sections + disks)
    sections = []
    for i in range(n_sections):
        n_tendons = 3 + (i % 2)  # 3 or 4 tendons, unevenly spaced
        angles = (np.arange(n_tendons) * 360.0 / n_tendons + rng.uniform(-20, 20, n_tendons)).tolist()
        sections.append({"length": float(rng.uniform(0.04, 0.1)), "pitch_radius": float(rng.uniform(0.004, 0.008)),
                         "tendon_angles_deg": angles, "max_bending": 3.0})
    return parse_model({
        "name": f"loops-{n_sections}x{disks}", "sections": sections,
        "mechanics": {"youngs_modulus": 60e9, "poisson_ratio": 0.3, "backbone_radius": 0.0006,
                      "disks_per_section": [disks + (i % 2) for i in range(n_sections)], "disk_mass": 0.002,
                      "backbone_density": 6450.0, "tip_mass": 0.005, "gravity": [0.0, -9.81, -1.0]}})


def _inputs(S, model, rng):
    n = S.n_unknowns // 6
    x = S.strain_start + np.tile([1e-5, 1e-5, 1e-5, 0.5, 0.5, 0.2], n) * rng.standard_normal(S.n_unknowns)
    return x, rng.uniform(0.0, 4.0, model.n_tendons), rng.normal(0.0, 0.3, 3), rng.normal(0.0, 0.01, 3)


def _same(a, b, what):
    a, b = np.asarray(a, float), np.asarray(b, float)
    assert a.shape == b.shape, what
    assert np.all(np.isfinite(a)), what
    scale = max(np.max(np.abs(a)), 1e-300)
    assert np.max(np.abs(a - b)) <= REL * scale, (what, np.max(np.abs(a - b)) / scale)


@pytest.mark.parametrize("n_sections", [1, 2, 3, 5])
@pytest.mark.parametrize("disks", [2, 5])
@pytest.mark.parametrize("method", ["disks", "cosserat"])
def test_the_loops_equal_the_unrolled_graph(method, n_sections, disks):
    model = _model(n_sections, disks)
    loops, unrolled = ({"disks": disks_statics, "cosserat": cosserat_statics}[method](model),
                       {"disks": disks_statics_unrolled, "cosserat": cosserat_statics_unrolled}[method](model))
    assert (loops.n_unknowns, loops.n_disks) == (unrolled.n_unknowns, unrolled.n_disks)
    rng = np.random.default_rng(7)
    for _ in range(3):
        args = _inputs(unrolled, model, rng)
        for fn in ("residual", "balance"):
            for name, a, b in zip(getattr(unrolled, fn).name_out(), getattr(unrolled, fn)(*args),
                                  getattr(loops, fn)(*args)):
                _same(a, b, f"{method} {fn} {name}")
        for name, a, b in zip(("positions", "rotations"), unrolled.frames(*args[:2]), loops.frames(*args[:2])):
            _same(a, b, f"{method} frames {name}")
