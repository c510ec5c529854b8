"""Lane-parallel C of a generated function: one call evaluates it at PCC_LANES points at once.

CasADi's code generator writes one scalar evaluation. For batches the runtime evaluates the
6-DOF IK's normal equations at several targets together, and this module writes that code from
the same CasADi algorithm, instruction by instruction, on a vector of PCC_LANES reals:

    DIR/pcc_lanes_<precision>.c/.h   pccgen_<name>_lanes(in..., out...) for every LANE_FUNCTIONS entry

Arrays are lane-interleaved: entry i of lane l is at [i * PCC_LANES + l]. Every lane performs
exactly the operations of the scalar function in the same order (additions, multiplications,
divisions: IEEE, no contraction), so each lane's result equals the scalar function's bit for
bit (tests/test_lanes.py). Only arithmetic instructions are supported: the functions are built
``bounded`` (pcckit.symbolic.kinematics.half_angle_terms), with no libm call or branch.

With GCC or Clang the lanes are one vector type (``vector_size``), which the compiler maps onto
SSE2, AVX2 (the build compiles the file a second time with -mavx2 and a name suffix, chosen at run
time) or NEON; any other C99 compiler gets the same operations as loops over a struct
(``PCC_LANES_PORTABLE`` selects this path everywhere).
"""

from __future__ import annotations

import math

import casadi as ca

from pcckit.model import RobotModel

from pcckit.codegen.cstrings import c_string

LANES = 4
LANE_FUNCTIONS = ("ik_pose_normal",)

_OPS = {getattr(ca, n): n for n in dir(ca) if n.startswith("OP_")}
_BINARY = {"OP_ADD": "ADD", "OP_SUB": "SUB", "OP_MUL": "MUL", "OP_DIV": "DIV"}


class LaneError(ValueError):
    """The function holds an instruction the lane code does not support."""


def casadi_constant(v: float) -> str:
    """A constant as CasADi's code generator writes it (CodeGenerator::constant), so that the
    float build rounds the same decimal string as the scalar code does."""
    if not math.isfinite(v):
        raise LaneError(f"constant {v!r} has no lane form")
    if float(int(v)) == v:
        return f"{int(v)}."
    return f"{v:.16e}"


def lane_body(f: ca.Function, name: str, precision: str = "double") -> list[str]:
    """The C function ``name`` evaluating ``f`` on every lane (pcc_lv and the LV_ macros)."""
    n_in, n_out = f.n_in(), f.n_out()
    params = [f"const PCC_LANE_REAL *restrict in{i}" for i in range(n_in)]
    params += [f"PCC_LANE_REAL *restrict out{i}" for i in range(n_out)]
    sig = ", ".join(params)
    lines = [f"void {name}({sig}) {{"]
    names = ", ".join(f"a{j:03d}" for j in range(f.sz_w()))
    lines.append(f"  pcc_lv {names};")
    for k in range(f.n_instructions()):
        op = _OPS.get(f.instruction_id(k), f.instruction_id(k))
        i, o = f.instruction_input(k), f.instruction_output(k)
        if op == "OP_OUTPUT":
            lines.append(f"  LV_STORE(out{o[0]} + {o[1] * LANES}, a{i[0]:03d});")
            continue
        d = f"a{o[0]:03d}"
        if op == "OP_CONST":
            literal = casadi_constant(f.instruction_constant(k)) + ("f" if precision == "float" else "")
            lines.append(f"  {d} = LV_CONST({literal});")
        elif op == "OP_INPUT":
            lines.append(f"  LV_LOAD({d}, in{i[0]} + {i[1] * LANES});")
        elif op in _BINARY:
            lines.append(f"  {d} = LV_{_BINARY[op]}(a{i[0]:03d}, a{i[1]:03d});")
        elif op == "OP_SQ":
            lines.append(f"  {d} = LV_MUL(a{i[0]:03d}, a{i[0]:03d});")
        elif op == "OP_TWICE":  # 2 x = x + x exactly
            lines.append(f"  {d} = LV_ADD(a{i[0]:03d}, a{i[0]:03d});")
        elif op == "OP_NEG":
            lines.append(f"  {d} = LV_NEG(a{i[0]:03d});")
        else:
            raise LaneError(f"{f.name()}: instruction {op} has no lane form (build the function bounded)")
    lines.append("}")
    return lines


def ldl_lanes_body(n: int, name: str) -> list[str]:
    """(A + lam I) x = b on every lane, for n x n symmetric A (column-major): the operations of
    ldl_solve in runtime/src/pcc_linalg.h, in its order, unrolled. D receives the pivots; a lane's
    x is ldl_solve's when all its pivots are > 0 (else ldl_solve reports the matrix not positive
    definite and the lane's x is meaningless)."""
    lines = [f"void {name}(const PCC_LANE_REAL *restrict A, const PCC_LANE_REAL *restrict lam, "
             "const PCC_LANE_REAL *restrict b, PCC_LANE_REAL *restrict x, PCC_LANE_REAL *restrict D) {"]
    lines.append("  pcc_lv a, lm, v, " + ", ".join(
        [f"L{i}_{j}" for j in range(n) for i in range(j + 1, n)] + [f"d{j}" for j in range(n)]
        + [f"inv{j}" for j in range(n)] + [f"t{k}" for k in range(n - 1)] + [f"x{i}" for i in range(n)]) + ";")
    lines.append("  LV_LOAD(lm, lam);")
    for j in range(n):
        lines.append(f"  LV_LOAD(a, A + {(j + j * n) * LANES});")
        lines.append(f"  d{j} = LV_ADD(a, lm);")
        for k in range(j):
            lines.append(f"  t{k} = LV_MUL(L{j}_{k}, d{k});")
            lines.append(f"  d{j} = LV_SUB(d{j}, LV_MUL(t{k}, L{j}_{k}));")
        lines.append(f"  LV_STORE(D + {j * LANES}, d{j});")
        lines.append(f"  inv{j} = LV_DIV(LV_CONST(1.0), d{j});")
        for i in range(j + 1, n):
            lines.append(f"  LV_LOAD(v, A + {(i + j * n) * LANES});")
            for k in range(j):
                lines.append(f"  v = LV_SUB(v, LV_MUL(L{i}_{k}, t{k}));")
            lines.append(f"  L{i}_{j} = LV_MUL(v, inv{j});")
    for i in range(n):  # L y = b
        lines.append(f"  LV_LOAD(x{i}, b + {i * LANES});")
        for k in range(i):
            lines.append(f"  x{i} = LV_SUB(x{i}, LV_MUL(L{i}_{k}, x{k}));")
    for i in reversed(range(n)):  # D L^T x = y
        lines.append(f"  x{i} = LV_MUL(x{i}, inv{i});")
        for k in range(i + 1, n):
            lines.append(f"  x{i} = LV_SUB(x{i}, LV_MUL(L{k}_{i}, x{k}));")
    for i in range(n):
        lines.append(f"  LV_STORE(x + {i * LANES}, x{i});")
    lines.append("}")
    return lines


def _prelude(real: str) -> list[str]:
    return [
        "#include <string.h>",
        "",
        f"#define PCC_LANE_REAL {real}",
        "#ifndef PCC_LANES_SUFFIX /* the build's second, AVX2 compilation names its functions _avx2 */",
        "#define PCC_LANES_SUFFIX",
        "#endif",
        "#define PCC_LANES_CAT2(a, b) a##b",
        "#define PCC_LANES_CAT(a, b) PCC_LANES_CAT2(a, b)",
        "",
        "#if (defined(__GNUC__) || defined(__clang__)) && !defined(PCC_LANES_PORTABLE)",
        f"typedef {real} pcc_lv __attribute__((vector_size({LANES} * sizeof({real}))));",
        "#define LV_LOAD(d, p) memcpy(&(d), (p), sizeof(pcc_lv))",
        "#define LV_STORE(p, a) memcpy((p), &(a), sizeof(pcc_lv))",
        "#define LV_CONST(c) ((pcc_lv){" + ", ".join(["c"] * LANES) + "})",
        "#define LV_ADD(a, b) ((a) + (b))",
        "#define LV_SUB(a, b) ((a) - (b))",
        "#define LV_MUL(a, b) ((a) * (b))",
        "#define LV_DIV(a, b) ((a) / (b))",
        "#define LV_NEG(a) (-(a))",
        "#else",
        f"typedef struct {{ {real} v[{LANES}]; }} pcc_lv;",
        f"static pcc_lv lv_const({real} c) {{ pcc_lv r; int l; for (l = 0; l < {LANES}; ++l) r.v[l] = c; return r; }}",
        *[f"static pcc_lv lv_{op}(pcc_lv a, pcc_lv b) {{ pcc_lv r; int l; for (l = 0; l < {LANES}; ++l) "
          f"r.v[l] = a.v[l] {sym} b.v[l]; return r; }}"
          for op, sym in (("add", "+"), ("sub", "-"), ("mul", "*"), ("div", "/"))],
        f"static pcc_lv lv_neg(pcc_lv a) {{ pcc_lv r; int l; for (l = 0; l < {LANES}; ++l) r.v[l] = -a.v[l]; return r; }}",
        "#define LV_LOAD(d, p) memcpy((d).v, (p), sizeof(pcc_lv))",
        "#define LV_STORE(p, a) memcpy((p), (a).v, sizeof(pcc_lv))",
        "#define LV_CONST(c) lv_const(c)",
        "#define LV_ADD(a, b) lv_add(a, b)",
        "#define LV_SUB(a, b) lv_sub(a, b)",
        "#define LV_MUL(a, b) lv_mul(a, b)",
        "#define LV_DIV(a, b) lv_div(a, b)",
        "#define LV_NEG(a) lv_neg(a)",
        "#endif",
        "",
    ]


def lane_sources(model: RobotModel, functions: dict[str, ca.Function], precision: str) -> tuple[str, str]:
    """(pcc_lanes_<precision>.c, .h) for the scalar C functions ``functions`` (by short name)."""
    real = "float" if precision == "float" else "double"
    head = [f"/* Generated by pcckit.codegen.lanes for model {c_string(model.name)}; do not edit. */"]
    guard = f"PCC_LANES_{precision.upper()}_H"
    h = [*head, f"#ifndef {guard}", f"#define {guard}", "", f"#define PCC_LANES {LANES}", ""]
    c = [*head, f'#include "pcc_lanes_{precision}.h"', "", *_prelude(real)]
    for short in LANE_FUNCTIONS:
        f = functions[short]
        ins = ", ".join(f"{f.name_in(i)}[{f.nnz_in(i)}]" for i in range(f.n_in()))
        outs = ", ".join(f"{f.name_out(i)}[{f.nnz_out(i)}]" for i in range(f.n_out()))
        doc = (f"/* {f.name()} on PCC_LANES points: ({ins}) -> ({outs}), each array lane-interleaved "
               f"(entry i of lane l at [i * PCC_LANES + l]) */")
        params = ", ".join([f"const {real} *in{i}" for i in range(f.n_in())] + [f"{real} *out{i}" for i in range(f.n_out())])
        h += [doc, f"void {f.name()}_lanes({params});", f"void {f.name()}_lanes_avx2({params});", ""]
        c += [doc, *lane_body(f, f"PCC_LANES_CAT({f.name()}_lanes, PCC_LANES_SUFFIX)", precision), ""]
    n = model.n_config
    doc = (f"/* (A + lam I) x = b on PCC_LANES {n}x{n} systems (A[{n * n}] column-major, lam[1], b[{n}] -> "
           f"x[{n}], pivots D[{n}]), lane-interleaved: ldl_solve's operations (pcc_linalg.h); a lane is "
           "solved when all its pivots are > 0 */")
    params = f"const {real} *A, const {real} *lam, const {real} *b, {real} *x, {real} *D"
    h += [doc, f"void pccgen_ldl_solve_lanes({params});", f"void pccgen_ldl_solve_lanes_avx2({params});", ""]
    body = ldl_lanes_body(n, "PCC_LANES_CAT(pccgen_ldl_solve_lanes, PCC_LANES_SUFFIX)")
    if precision == "float":
        body = [ln.replace("LV_CONST(1.0)", "LV_CONST(1.0f)") for ln in body]
    c += [doc, *body, ""]
    h += [f"#endif /* {guard} */", ""]
    return "\n".join(c), "\n".join(h)
