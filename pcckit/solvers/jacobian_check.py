"""Exact Jacobians against central finite differences, at random, straight and near-straight points."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pcckit.model import RobotModel
from pcckit.symbolic import model_functions

from pcckit.geometry import quaternion_to_rotation, to_bending

FD_STEP = 1e-6
#: functions whose first output is angles (roll, pitch: a hanging robot's roll sits at +-pi)
ANGLE_OUTPUTS = ("imu_attitude",)
TOLERANCE = 1e-6  # on |J - J_fd| / max(1, |J|_max); central differences are good to ~1e-9 here


@dataclass
class JacobianReport:
    name: str
    points: int
    max_abs_error: float
    max_rel_error: float

    @property
    def ok(self) -> bool:
        return self.max_rel_error <= TOLERANCE


def _test_configs(model: RobotModel, rng, count: int, paper: bool) -> list[np.ndarray]:
    """Straight, near-straight (1e-12 ... 1e-3 rad), near the series switch (0.2 rad) and random."""
    n = model.n_sections
    radii = np.array(model.max_bending)
    alphas = [np.zeros(n)] + [np.full(n, s) for s in (1e-12, 1e-8, 1e-5, 1e-3, 0.2 - 1e-7, 0.2 + 1e-7)]
    alphas += [radii * rng.uniform(0, 1, n) for _ in range(count)]
    out = []
    for a in alphas:
        ab = np.column_stack([a, rng.uniform(-math.pi, math.pi, n)])
        out.append(ab.ravel() if paper else to_bending(ab))
    return out


def _other_inputs(fn, k: int, rng) -> list[np.ndarray]:
    args = []
    for i in range(fn.n_in()):
        if i == k:
            args.append(None)
            continue
        shape = fn.size_in(i)
        if shape == (3, 3):
            args.append(quaternion_to_rotation(rng.normal(size=4)))
        else:
            v = rng.normal(size=shape[0] * shape[1])
            if fn.name_in(i).startswith("g"):
                v = (v.reshape(-1, 3) / np.linalg.norm(v.reshape(-1, 3), axis=1, keepdims=True)).ravel()
            args.append(v)
    return args


def check_jacobians(model: RobotModel, count: int = 40, seed: int = 0, evaluators=None) -> list[JacobianReport]:
    """One report per function with an exact-Jacobian output.

    ``evaluators`` optionally maps a function name to another evaluator with the same signature
    (for instance compiled C) whose Jacobian is checked instead of CasADi's.
    """
    rng = np.random.default_rng(seed)
    reports = []
    for name, (fn, k) in model_functions(model).jacobian_functions().items():
        evaluate = (evaluators or {}).get(name, fn)
        size = fn.size_in(k)[0]
        if name == "fk_section_paper":
            points = [c[:2] for c in _test_configs(model, rng, count, paper=True)]
        else:
            points = _test_configs(model, rng, count, paper=name == "ik_paper")
            if size != points[0].size:
                points = [p[:size] for p in points]
        worst_abs = worst_rel = 0.0
        for x in points:
            args = _other_inputs(fn, k, rng)

            def f(xx):
                a = list(args)
                a[k] = xx
                return np.asarray(fn(*a)[0], dtype=float).ravel()

            a = list(args)
            a[k] = x
            J = np.asarray(evaluate(*a)[1], dtype=float)
            Jfd = np.empty_like(J)
            for j in range(size):
                e = np.zeros(size)
                e[j] = FD_STEP
                d = f(x + e) - f(x - e)
                if name in ANGLE_OUTPUTS:  # angles differenced on the circle: a roll near pi wraps
                    d = np.arctan2(np.sin(d), np.cos(d))
                Jfd[:, j] = d / (2 * FD_STEP)
            err = float(np.max(np.abs(J - Jfd))) if J.size else 0.0
            if not np.all(np.isfinite(J)):
                err = math.inf
            worst_abs = max(worst_abs, err)
            worst_rel = max(worst_rel, err / max(1.0, float(np.max(np.abs(J))) if J.size else 1.0))
        reports.append(JacobianReport(name, len(points), worst_abs, worst_rel))
    return reports
