"""Rod statics (the disks and cosserat models): tdcr-modeling's published example, Euler-Bernoulli,
constant curvature under one tendon, an independent shooting solution, exact Jacobians, loads that
must agree, and bad input."""

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from pcckit.results import InputError
from pcckit.solvers.statics import solve_statics
from pcckit.model import load_model
from pcckit.symbolic.mechanics import METHODS
from pcckit.symbolic.statics import statics_model


@pytest.fixture(scope="module")
def rao():
    return load_model("rao2021-two-section")


TDCR_REFERENCE = Path(__file__).resolve().parents[1] / "docs" / "references" / "tdcr-modeling.json"


def tdcr_cases():
    """tdcr-modeling's own tips (docs/references/tdcr-modeling.json, from scripts/reference_tdcr.py)."""
    return json.loads(TDCR_REFERENCE.read_text())["cases"]


@pytest.mark.parametrize("backend", ["python", "c"])
def test_tdcr_modeling_references(rao, backend):
    """Every case where tdcr-modeling's model says it converged: its subsegment model's tip within
    5 um of `disks`, its Cosserat rod's within 1 um of `cosserat`. Its Cosserat rod on the example
    (no tip force) stops short of equilibrium by its own residual, and is recorded as no reference."""
    cases = tdcr_cases()
    used = 0
    for c in cases:
        if not c["reference"]:
            assert not c["success"] and c["residual"] > 1e-6
            continue
        method, tol = {"subsegment": ("disks", 5e-6), "cosserat": ("cosserat", 1e-6)}[c["model"]]
        r = solve_statics(rao, c["tensions"], tip_force=c["tip_force"], method=method, backend=backend)
        assert r.converged, c
        assert np.linalg.norm(r.tip_position - c["tip"]) < tol, (c, r.tip_position)
        used += 1
    assert used == 5 and [c["model"] for c in cases if not c["reference"]] == ["cosserat"]


def test_rao_example_matches_tdcr_modeling(rao):
    """tdcr-modeling's example: tensions (4, 0, 0, 0, 2, 0) N, no load; its subsegment Cosserat
    model's tip (the reference file's) within 5 um."""
    example = next(c for c in tdcr_cases() if c["case"] == "example" and c["model"] == "subsegment")
    r = solve_statics(rao, [4, 0, 0, 0, 2, 0])
    assert r.converged and r.residual < 1e-9 and r.iterations < 20
    assert np.linalg.norm(r.tip_position - example["tip"]) < 5e-6
    # a warm start from it solves a nearby case in a few steps
    near = solve_statics(rao, [4, 0, 0, 0, 2.05, 0], start=r.strains)
    assert near.converged and near.iterations <= 4
    R = r.disk_rotations
    np.testing.assert_allclose(R @ R.transpose(0, 2, 1), np.tile(np.eye(3), (len(R), 1, 1)), atol=1e-8)


@pytest.mark.parametrize("method", METHODS)
def test_cantilever_against_euler_bernoulli(rao, method):
    """No tension, a small lateral tip force: the tip deflects F L^3 / (3 E I)."""
    F, L = 1e-3, sum(s.length for s in rao.sections)
    EI = rao.mechanics.youngs_modulus * rao.mechanics.second_moment
    r = solve_statics(rao, np.zeros(6), tip_force=[F, 0, 0], method=method)
    assert r.converged
    assert r.tip_position[0] == pytest.approx(F * L ** 3 / (3 * EI), rel=2e-3)
    assert abs(r.tip_position[1]) < 1e-12 and r.tip_position[2] == pytest.approx(L, abs=1e-5)


@pytest.mark.parametrize("method", METHODS)
def test_payload_equals_a_tip_force(rao, method):
    """A tip mass under gravity and the same weight as an external tip force give one shape."""
    heavy = dataclasses.replace(rao, mechanics=dataclasses.replace(rao.mechanics, tip_mass=0.01,
                                                                   gravity=(0.0, -9.81, 0.0)))
    a = solve_statics(heavy, [1, 0, 0, 0, 0.5, 0], method=method)
    b = solve_statics(rao, [1, 0, 0, 0, 0.5, 0], tip_force=[0, -0.0981, 0], method=method)
    assert a.converged and b.converged
    np.testing.assert_allclose(a.disk_positions, b.disk_positions, atol=1e-10)


@pytest.mark.parametrize("method", METHODS)
def test_jacobian_against_finite_differences(rao, method):
    S = statics_model(rao, method)
    rng = np.random.default_rng(2)
    x = S.strain_start + rng.normal(0, 1e-2, S.n_unknowns) * np.tile([1e-3, 1e-3, 1e-3, 1, 1, 1], S.n_unknowns // 6)
    args = ([2, 0.5, 0, 1, 0, 0.3], [0.01, 0, -0.02], [0, 0.001, 0])
    out = [np.asarray(a, float) for a in S.residual(x, *args)]
    J, J_tau, dl, dl_tau = out[1], out[2], out[4], out[5]

    def value(xx, tt):
        o = S.residual(xx, tt, *args[1:])
        return np.concatenate([np.asarray(o[0], float).ravel(), np.asarray(o[3], float).ravel()])

    both, both_tau = np.vstack([J, dl]), np.vstack([J_tau, dl_tau])
    for j in rng.choice(S.n_unknowns, min(12, S.n_unknowns), replace=False):
        h = 1e-9 if j % 6 < 3 else 1e-5  # shear/extension strains are stiff, bending ones are not
        e = np.zeros_like(x)
        e[j] = h
        fd = (value(x + e, args[0]) - value(x - e, args[0])) / (2 * h)
        np.testing.assert_allclose(both[:, j], fd, rtol=1e-5, atol=1e-6 * np.abs(both).max())
    for k in range(6):  # the tensions
        e = np.zeros(6)
        e[k] = 1e-4
        fd = (value(x, np.add(args[0], e)) - value(x, np.subtract(args[0], e))) / 2e-4
        np.testing.assert_allclose(both_tau[:, k], fd, rtol=1e-5, atol=1e-7 * max(np.abs(both_tau).max(), 1.0))


def test_cosserat_one_tendon_gives_constant_curvature(rao):
    """One section, one tendon at pitch radius r pulled with T, no gravity: u = T r / (E I) about
    the disk x axis and the extension 1 - T / (E A) everywhere, so the disks lie on a circle."""
    mech = dataclasses.replace(rao.mechanics, disks_per_section=(10,))
    one = dataclasses.replace(rao, sections=rao.sections[:1], mechanics=mech)
    T, r, L = 3.0, rao.sections[0].pitch_radius, rao.sections[0].length
    res = solve_statics(one, [T, 0, 0], method="cosserat")
    assert res.converged
    kappa, stretch = T * r / (mech.youngs_modulus * mech.second_moment), 1 - T / (mech.youngs_modulus * mech.area)
    np.testing.assert_allclose(res.strains, [0, 0, stretch, -kappa, 0, 0], atol=1e-9)
    s = L * np.arange(1, 11) / 10  # the tendon at +y bends the section towards +y
    expected = stretch * np.stack([0 * s, (1 - np.cos(kappa * s)) / kappa, np.sin(kappa * s) / kappa], axis=1)
    np.testing.assert_allclose(res.disk_positions, expected, atol=1e-7)  # RK4, one step per disk spacing
    # the tendon paths run at r from the backbone: (1 - T/EA) - kappa r_y per unit length
    r_y = r * np.sin(np.radians(one.sections[0].tendon_angles_deg))
    np.testing.assert_allclose(res.tendon_lengths, L * (stretch - kappa * r_y), atol=1e-12)


def test_disks_tendon_lengths_are_the_hole_to_hole_paths(rao):
    from pcckit.solvers.statics import tendon_path_lengths

    res = solve_statics(rao, [2, 0, 1, 0, 3, 0], tip_force=[0.02, 0, 0])
    np.testing.assert_allclose(res.tendon_lengths, tendon_path_lengths(rao, res.disk_positions, res.disk_rotations),
                               atol=1e-14)


def _shooting_cosserat(model, tensions, tip_force, base_strains):
    """The cosserat model written independently: Rucker & Webster's rod with continuous tendons in
    numpy, integrated by scipy's adaptive RK45 from the base strains (tdcr-modeling's scheme: six
    unknowns, the point loads of section 1's tendons applied where it ends). Returns the tip
    balance residual (N, N m) and the tip position."""
    from scipy.integrate import solve_ivp

    mech = model.mechanics
    E, G, A, I = mech.youngs_modulus, mech.shear_modulus, mech.area, mech.second_moment
    Kse, Kbt = np.diag([G * A, G * A, E * A]), np.diag([E * I, E * I, 2 * G * I])
    hat = lambda w: np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])
    holes = [np.array([s.pitch_radius * np.cos(t), s.pitch_radius * np.sin(t), 0]) for s in model.sections
             for t in s.tendon_angles]
    tau = np.asarray(tensions, float)
    e3 = np.array([0, 0, 1.0])

    def ode(_, y, active):
        R, v, u = y[3:12].reshape(3, 3), y[12:15], y[15:18]
        M, rhs = np.block([[Kse, np.zeros((3, 3))], [np.zeros((3, 3)), Kbt]]), np.zeros(6)
        rhs[:3] = -hat(u) @ Kse @ (v - e3)
        rhs[3:] = -hat(u) @ Kbt @ u - hat(v) @ Kse @ (v - e3)
        for k in active:
            pd = hat(u) @ holes[k] + v
            Ak = -tau[k] * hat(pd) @ hat(pd) / np.linalg.norm(pd) ** 3
            Bk = hat(holes[k]) @ Ak
            M[:3, :3] += Ak
            M[:3, 3:] -= Ak @ hat(holes[k])
            M[3:, :3] += Bk
            M[3:, 3:] -= Bk @ hat(holes[k])
            ak = Ak @ hat(u) @ pd
            rhs[:3] -= ak
            rhs[3:] -= hat(holes[k]) @ ak
        vu = np.linalg.solve(M, rhs)
        return np.concatenate([R @ v, (R @ hat(u)).ravel(), vu])

    def point_load(y, ks):
        R, v, u = y[3:12].reshape(3, 3), y[12:15], y[15:18]
        F, L = np.zeros(3), np.zeros(3)
        for k in ks:
            pd = R @ (hat(u) @ holes[k] + v)
            Fk = -tau[k] * pd / np.linalg.norm(pd)
            F, L = F + Fk, L + np.cross(R @ holes[k], Fk)
        return F, L

    def shoot(guess):
        y = np.concatenate([np.zeros(3), np.eye(3).ravel(), guess])
        for j, sec in enumerate(model.sections):
            active = [k for k in range(6) if k >= 3 * j]
            y = solve_ivp(ode, (0, sec.length), y, args=(active,), rtol=1e-10, atol=1e-12).y[:, -1]
            F, L = point_load(y, range(3 * j, 3 * j + 3))
            R = y[3:12].reshape(3, 3)
            if j == 0:  # n(s-) = n(s+) + F
                y[12:15] -= np.linalg.solve(Kse, R.T @ F)
                y[15:18] -= np.linalg.solve(Kbt, R.T @ L)
        n = R @ Kse @ (y[12:15] - e3)
        m = R @ Kbt @ y[15:18]
        return np.concatenate([n - F - tip_force, m - L]), y

    r, y = shoot(np.asarray(base_strains, float))
    return r, y[:3]


@pytest.mark.parametrize("tensions, tip_force", [([4, 0, 0, 0, 2, 0], [0, 0, 0]),
                                                 ([0, 3, 0, 1.5, 0, 2.5], [0.05, -0.1, 0.02])])
def test_cosserat_against_independent_shooting(rao, tensions, tip_force):
    """The solution satisfies the independently written equations, to their integration tolerance."""
    res = solve_statics(rao, tensions, tip_force=tip_force, method="cosserat")
    assert res.converged
    balance, tip = _shooting_cosserat(rao, tensions, np.array(tip_force), res.strains[:6])
    assert np.max(np.abs(balance[:3])) < 1e-5 and np.max(np.abs(balance[3:])) < 1e-7
    np.testing.assert_allclose(res.tip_position, tip, atol=2e-6)


def test_disks_approach_cosserat_as_disks_multiply(rao):
    """Straight tendon segments between ever closer disks approach continuous routing."""
    def gap(n):
        model = dataclasses.replace(rao, mechanics=dataclasses.replace(rao.mechanics, disks_per_section=(n, n)))
        a, b = (solve_statics(model, [4, 0, 0, 0, 2, 0], method=m) for m in ("disks", "cosserat"))
        assert a.converged and b.converged
        return np.linalg.norm(a.tip_position - b.tip_position)

    g10, g40 = gap(10), gap(40)
    assert g40 < 5e-4 and g40 < g10 / 10  # a second-order approach: 16x closer for 4x the disks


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

    from pcckit.cli import main

    assert main(["statics", "--model", "rao2021-two-section", "--tensions", "4", "0", "0", "0", "2", "0", "--json"]) == 0
    rec = json.loads(capsys.readouterr().out)
    assert rec["converged"] and set(rec) >= {"iterations", "tip", "disks", "sections", "tendon_lengths"}
    assert len(rec["disks"]) == 20 and len(rec["sections"]) == 2 and len(rec["tendon_lengths"]) == 6
    example = next(c for c in tdcr_cases() if c["case"] == "example" and c["model"] == "subsegment")
    assert np.linalg.norm(np.array(rec["tip"]["position"]) - example["tip"]) < 5e-6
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


@pytest.mark.parametrize("method", METHODS)
def test_c_statics_equal_python(rao, method):
    """The generated C takes the same Newton steps as the Python backend, to rounding."""
    for tensions, force in (([4, 0, 0, 0, 2, 0], [0, 0, 0]), ([0, 1.5, 0, 2, 0, 1], [0.05, -0.1, 0.02])):
        a = solve_statics(rao, tensions, force, method=method)
        b = solve_statics(rao, tensions, force, method=method, backend="c")
        assert a.converged and b.converged and a.iterations == b.iterations
        np.testing.assert_allclose(b.disk_positions, a.disk_positions, atol=1e-12)
        np.testing.assert_allclose(b.disk_rotations, a.disk_rotations, atol=1e-12)
        np.testing.assert_allclose(b.tendon_lengths, a.tendon_lengths, atol=1e-13)


@pytest.mark.parametrize("method", METHODS)
def test_c_statics_kept_jacobian_reaches_the_same_shapes(rao, method):
    """Warm solves that keep the factorisation (chord steps, refactored when they stop contracting)
    end where fresh solves do; two works in two threads do not disturb each other."""
    import threading

    from pcckit.solvers.statics import c_statics

    cs = c_statics(rao)
    todo = [(np.array([4, 0, 0, 0, 2, 0]) + 0.05 * k * np.array([-1, 1, 0, 0, 0, 1]), np.array([0.01 * k, 0, 0]))
            for k in range(12)]
    fresh = [solve_statics(rao, t, f, method=method).strains for t, f in todo]

    def run(out):
        work, x = cs.new_work(), statics_model(rao, method).strain_start.copy()
        for t, f in todo:
            info = cs.solve_raw(method, t, f, np.zeros(3), x, reuse_jacobian=True, work=work)
            out.append((info.status, info.jacobians, x.copy()))

    results = [[], []]
    threads = [threading.Thread(target=run, args=(r,)) for r in results]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    assert results[0][0][0] == 0 and [r[:2] for r in results[0]] == [r[:2] for r in results[1]]
    assert sum(r[1] for r in results[0]) < len(todo)  # most solves reuse the factorisation
    for (status, _, x), ref in zip(results[0], fresh):
        assert status == 0
        np.testing.assert_allclose(x, ref, atol=1e-6 * np.abs(ref).max())


def test_c_statics_refuse_bad_input(rao):
    from pcckit.solvers.statics import c_statics

    cs = c_statics(rao)
    x = statics_model(rao, "disks").strain_start.copy()
    for tensions in ([1, 0, 0, np.nan, 0, 0], [1, 0, 0, -1, 0, 0], [np.inf, 0, 0, 0, 0, 0]):
        assert cs.solve_raw("disks", tensions, np.zeros(3), np.zeros(3), x).status == -1
    assert cs.solve_raw("disks", [1, 0, 0, 0, 0, 0], [0, np.nan, 0], np.zeros(3), x).status == -1
    with pytest.raises(Exception, match="no \\[mechanics\\] table"):
        c_statics(dataclasses.replace(rao, has_mechanics=False))


@pytest.mark.parametrize("method", METHODS)
def test_c_statics_with_tendon_springs(rao, method):
    """Tendons as springs (tension = k max(0, path - free length)), solved with the shape: the
    tensions match the stretch of the solved paths, and the plain solve with those tensions gives
    the same shape; a tendon paid out beyond its path goes slack."""
    from pcckit.solvers.statics import c_statics

    cs = c_statics(rao)
    S = statics_model(rao, method)
    k = 2e4
    straight = solve_statics(rao, np.zeros(6), method=method)
    free = straight.tendon_lengths - np.array([2e-4, 0, 0, 0, 1e-4, 0]) + np.array([0, 5e-3, 0, 0, 0, 0])
    x, tau = S.strain_start.copy(), np.zeros(6)
    info = cs.solve_stretch_raw(method, free, k, [0.01, 0, 0], np.zeros(3), x, tau)
    assert info.status == 0
    lengths = cs.lengths(method, x, tau)[0]
    np.testing.assert_allclose(tau, k * np.maximum(0, lengths - free), atol=1e-8)
    assert tau[1] == 0 and tau[0] > 0.1 and tau[4] > 0.05
    plain = solve_statics(rao, tau, [0.01, 0, 0], method=method, backend="c")
    np.testing.assert_allclose(plain.strains, x, atol=1e-7)  # both within the 1e-9 N balance tolerance
