"""Rod statics (the disks model): tdcr-modeling's published example, Euler-Bernoulli, an exact
Jacobian, loads that must agree, and bad input."""

import dataclasses

import numpy as np
import pytest

from pcckit.runtime.fk import InputError
from pcckit.runtime.statics import solve_statics
from pcckit.symbolic import load_model
from pcckit.symbolic.mechanics import disks_statics


@pytest.fixture(scope="module")
def rao():
    return load_model("rao2021-two-section")


def test_rao_example_matches_tdcr_modeling(rao):
    """tdcr-modeling's example: tensions (4, 0, 0, 0, 2, 0) N, no load; its subsegment Cosserat
    model puts the tip at (0.129371, 0.145941, 0.334201) m."""
    r = solve_statics(rao, [4, 0, 0, 0, 2, 0])
    assert r.converged and r.residual < 1e-9 and r.iterations < 20
    assert np.linalg.norm(r.tip_position - [0.129371, 0.145941, 0.334201]) < 5e-4
    # a warm start from it solves a nearby case in a few steps
    near = solve_statics(rao, [4, 0, 0, 0, 2.05, 0], start=r.strains)
    assert near.converged and near.iterations <= 4
    R = r.disk_rotations
    np.testing.assert_allclose(R @ R.transpose(0, 2, 1), np.tile(np.eye(3), (len(R), 1, 1)), atol=1e-8)


def test_cantilever_against_euler_bernoulli(rao):
    """No tension, a small lateral tip force: the tip deflects F L^3 / (3 E I)."""
    F, L = 1e-3, sum(s.length for s in rao.sections)
    EI = rao.mechanics.youngs_modulus * rao.mechanics.second_moment
    r = solve_statics(rao, np.zeros(6), tip_force=[F, 0, 0])
    assert r.converged
    assert r.tip_position[0] == pytest.approx(F * L ** 3 / (3 * EI), rel=2e-3)
    assert abs(r.tip_position[1]) < 1e-12 and r.tip_position[2] == pytest.approx(L, abs=1e-5)


def test_payload_equals_a_tip_force(rao):
    """A tip mass under gravity and the same weight as an external tip force give one shape."""
    heavy = dataclasses.replace(rao, mechanics=dataclasses.replace(rao.mechanics, tip_mass=0.01,
                                                                   gravity=(0.0, -9.81, 0.0)))
    a = solve_statics(heavy, [1, 0, 0, 0, 0.5, 0])
    b = solve_statics(rao, [1, 0, 0, 0, 0.5, 0], tip_force=[0, -0.0981, 0])
    assert a.converged and b.converged
    np.testing.assert_allclose(a.disk_positions, b.disk_positions, atol=1e-10)


def test_jacobian_against_finite_differences(rao):
    S = disks_statics(rao)
    rng = np.random.default_rng(2)
    x = S.strain_start + rng.normal(0, 1e-2, S.n_unknowns) * np.tile([1e-3, 1e-3, 1e-3, 1, 1, 1], S.n_disks)
    args = ([2, 0.5, 0, 1, 0, 0.3], [0.01, 0, -0.02], [0, 0.001, 0])
    r0, J = (np.asarray(a, float) for a in S.residual(x, *args))
    for j in rng.choice(S.n_unknowns, 12, replace=False):
        h = 1e-7 * max(1.0, abs(x[j]))
        e = np.zeros_like(x)
        e[j] = h
        fd = (np.asarray(S.residual(x + e, *args)[0], float) - np.asarray(S.residual(x - e, *args)[0], float)) / (2 * h)
        np.testing.assert_allclose(J[:, j], fd.ravel(), rtol=1e-5, atol=1e-6 * np.abs(J).max())


@pytest.mark.parametrize("tensions, kw, message", [
    ([1, 2, 3], {}, "expected 6 tensions"),
    ([1, 0, 0, 0, -1, 0], {}, "tensions must be >= 0"),
    ([1, 0, 0, np.nan, 0, 0], {}, "finite"),
    ([1, 0, 0, 0, 0, 0], {"tip_force": [0, 0]}, "expected 3 tip force values"),
    ([1, 0, 0, 0, 0, 0], {"method": "beam"}, "unknown statics method"),
])
def test_bad_statics_input(rao, tensions, kw, message):
    with pytest.raises(InputError, match=message):
        solve_statics(rao, tensions, **kw)


def test_statics_cli(tmp_path, capsys):
    import json

    from pcckit.runtime.cli import main

    assert main(["statics", "--model", "rao2021-two-section", "--tensions", "4", "0", "0", "0", "2", "0", "--json"]) == 0
    rec = json.loads(capsys.readouterr().out)
    assert rec["converged"] and set(rec) >= {"iterations", "tip", "disks", "sections", "tendon_lengths"}
    assert len(rec["disks"]) == 20 and len(rec["sections"]) == 2 and len(rec["tendon_lengths"]) == 6
    np.testing.assert_allclose(rec["tip"]["position"], [0.129371, 0.145941, 0.334201], atol=5e-4)
    assert rec["disks"][-1] == rec["tip"]
    # tendon path lengths: section 1's tendons are shorter than section 2's, the pulled one shortest
    lengths = rec["tendon_lengths"]
    assert lengths[0] < min(lengths[1:3]) and max(lengths[:3]) < min(lengths[3:])
    f = tmp_path / "cases.jsonl"
    f.write_text('{"tensions": [4, 0, 0, 0, 2, 0]}\n\n{"tensions": [1]}\n{"tensions": [0, 0, 0, 0, 0, 0], '
                 '"tip_force": [0.001, 0, 0]}\n')
    assert main(["statics", "--model", "rao2021-two-section", "--batch", str(f), "--json"]) == 2
    out, err = capsys.readouterr()
    recs = [json.loads(x) for x in out.splitlines()]
    assert [r["line"] for r in recs] == [1, 2, 3, 4] and "error" in recs[2] and recs[3]["converged"]
    assert err.count("\n") == 1 and ":3:" in err
    for bad in (["--tensions", "1", "2"], ["--tensions", "1", "0", "0", "0", "nan", "0"], []):
        assert main(["statics", "--model", "rao2021-two-section", *bad]) == 2
        assert capsys.readouterr().err.count("\n") == 1
