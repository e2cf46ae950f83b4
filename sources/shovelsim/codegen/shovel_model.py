"""The planar rope-shovel model, derived once symbolically and generated into C and Python.

Coordinates ``q = (theta1, theta2, d3)``: swing angle of the house about the vertical axis,
handle angle at the saddle (from the machine x axis towards z, in the boom plane) and crowd
extension (saddle to bail pin along the handle). Payload mass ``M`` is an argument.

Bodies: house and boom (inertia about the swing axis), handle (slender, centre L/2 behind the
bail pin), dipper and payload (centres offset from the bail pin in the handle frame), and the
swing and crowd motors reflected through their ratios. The bodies' own inertia about the
vertical axis is neglected against the house's (they contribute m x^2 through their position).

Lagrange's equations give ``A(q, M) q'' + h(q, q', M) = tau`` with ``h`` the Coriolis/centripetal
and gravity terms. The hoist rope runs from the drum over the sheave (radius r, over the top)
and leaves it tangentially towards the bail pin; its variable length is
``l(q) = r (pi - alpha) + sqrt(|B - S|^2 - r^2)`` and a rope tension ``Tp`` acts on the
coordinates as ``-Tp grad l``. ``alpha`` is the included rope angle (docs/theory.md section 2), and the
pin force per unit tension, in the boom-plane frame (x to the cabin, y down), is
``(cos psi1 + cos(psi1 + alpha), sin psi1 + sin(psi1 + alpha))``.

The estimator's per-filter terms are generated in C for LANES filters at a time (``sources/lib/lanes.h``): arrays
indexed ``[output][lane]``, the libm calls of the inputs (sin, cos) in a loop before the arithmetic's, so the
compiler vectorises the lanes' loop; Python gets the one-state version of every function.

``python -m shovelsim.codegen.shovel_model`` writes ``sources/lib/shovel_model.[ch]`` and
``sources/shovelsim/shovel_model_generated.py``; a test regenerates them and fails on drift.
"""

from __future__ import annotations

import sys
from pathlib import Path

import sympy as sp
from sympy.printing.c import C99CodePrinter
from sympy.printing.precedence import precedence

from shovelsim.paths import ROOT, SOURCES

C_HEADER = SOURCES / "lib" / "shovel_model.h"
C_SOURCE = SOURCES / "lib" / "shovel_model.c"
PY_MODULE = SOURCES / "shovelsim" / "machine" / "shovel_model_generated.py"

# Model parameters, in the order of the generated ShovelParams struct (all SI).
PARAMETERS = {
    "sheave_x": "sheave centre x [m]",
    "sheave_z": "sheave centre z [m]",
    "saddle_x": "saddle (shipper shaft) x [m]",
    "saddle_z": "saddle (shipper shaft) z [m]",
    "sheave_radius": "sheave pitch radius [m]",
    "psi1": "cabin-side rope leg angle below the horizontal [rad]",
    "handle_length": "handle length [m]",
    "handle_mass": "handle mass [kg]",
    "handle_inertia": "handle inertia about its centre [kg m^2]",
    "dipper_mass": "dipper mass [kg]",
    "dipper_inertia": "dipper inertia about its centre [kg m^2]",
    "dipper_com_along": "dipper centre ahead of the bail pin along the handle [m]",
    "dipper_com_normal": "dipper centre off the handle axis (+ up) [m]",
    "payload_com_along": "payload centre ahead of the bail pin along the handle [m]",
    "payload_com_normal": "payload centre off the handle axis (+ up) [m]",
    "house_inertia": "house and boom inertia about the swing axis [kg m^2]",
    "swing_ratio": "swing motor rad per swing rad",
    "swing_inertia": "swing motors' inertia at the motor shaft, all motors [kg m^2]",
    "crowd_ratio": "crowd motor rad per m of crowd extension",
    "crowd_inertia": "crowd motors' inertia at the motor shaft [kg m^2]",
    "gravity": "gravitational acceleration [m/s^2]",
}
ROPE_OUTPUTS = ("length", "grad_theta1", "grad_theta2", "grad_d3", "curvature", "alpha",
                "pin_x", "pin_y")
POINT_OUTPUTS = ("bail_x", "bail_z", "dipper_x", "dipper_z", "payload_x", "payload_z")
# The estimator's per-sample terms in one function (shared subexpressions), and with their exact partial
# derivatives for its Jacobian (docs/estimator.md): name, length; the C header gets each one's offset.
TERM_OUTPUTS = (("A", 9), ("h", 3), ("grad", 3), ("curvature", 1))
PARTIAL_OUTPUTS = TERM_OUTPUTS + (("dA_dq", 27), ("dh_dq", 9), ("dh_dqd", 9), ("dgrad_dq", 9),
                                  ("dcurvature_dq", 3), ("dcurvature_dqd", 3))


def derive():
    """Symbolic A, h, rope quantities and points; returns dicts of sympy expressions."""
    P = {name: sp.Symbol(name, real=True) for name in PARAMETERS}
    th1, th2, d3 = sp.symbols("q0 q1 q2", real=True)
    w1, w2, v3 = sp.symbols("qd0 qd1 qd2", real=True)
    M = sp.Symbol("payload", real=True)
    q, qd = [th1, th2, d3], [w1, w2, v3]

    e = sp.Matrix([sp.cos(th2), sp.sin(th2)])
    n = sp.Matrix([-sp.sin(th2), sp.cos(th2)])
    saddle = sp.Matrix([P["saddle_x"], P["saddle_z"]])
    bail = saddle + d3 * e
    handle = saddle + (d3 - P["handle_length"] / 2) * e
    dipper = bail + P["dipper_com_along"] * e + P["dipper_com_normal"] * n
    payload = bail + P["payload_com_along"] * e + P["payload_com_normal"] * n

    bodies = [(P["handle_mass"], handle), (P["dipper_mass"], dipper), (M, payload)]

    def planar_velocity(point):
        return point.jacobian(q) * sp.Matrix(qd)

    kinetic = sp.Rational(1, 2) * w1 ** 2 * (P["house_inertia"] + P["swing_inertia"] * P["swing_ratio"] ** 2
                                             + sum(m * r[0] ** 2 for m, r in bodies))
    kinetic += sum(sp.Rational(1, 2) * m * (planar_velocity(r).T * planar_velocity(r))[0] for m, r in bodies)
    kinetic += sp.Rational(1, 2) * (P["handle_inertia"] + P["dipper_inertia"]) * w2 ** 2
    kinetic += sp.Rational(1, 2) * P["crowd_inertia"] * P["crowd_ratio"] ** 2 * v3 ** 2
    potential = P["gravity"] * sum(m * r[1] for m, r in bodies)

    A = sp.Matrix(3, 3, lambda i, j: sp.expand(sp.diff(kinetic, qd[i], qd[j])))
    h = []
    for i in range(3):
        term = sp.diff(potential, q[i])
        for j in range(3):
            for k in range(3):
                christoffel = sp.diff(A[i, j], q[k]) - sp.Rational(1, 2) * sp.diff(A[j, k], q[i])
                if christoffel != 0:
                    term += christoffel * qd[j] * qd[k]
        h.append(term)

    sheave = sp.Matrix([P["sheave_x"], P["sheave_z"]])
    r = P["sheave_radius"]
    d = bail - sheave
    dist2 = d[0] ** 2 + d[1] ** 2
    tangent_angle = sp.atan2(d[1], d[0]) + sp.acos(r / sp.sqrt(dist2))  # front tangent point on the sheave
    leg_angle = tangent_angle + sp.pi / 2  # dipper-side leg, boom-plane frame (x to the cabin, y down)
    alpha = leg_angle - P["psi1"]
    length = r * (sp.pi - alpha) + sp.sqrt(dist2 - r ** 2)
    grad = [sp.diff(length, x) for x in q]
    curvature = sum(sp.diff(grad[i], q[j]) * qd[i] * qd[j] for i in range(3) for j in range(3))
    rope = {"length": length, "grad_theta1": grad[0], "grad_theta2": grad[1], "grad_d3": grad[2],
            "curvature": curvature, "alpha": alpha,
            "pin_x": sp.cos(P["psi1"]) + sp.cos(leg_angle), "pin_y": sp.sin(P["psi1"]) + sp.sin(leg_angle)}
    points = {"bail_x": bail[0], "bail_z": bail[1], "dipper_x": dipper[0], "dipper_z": dipper[1],
              "payload_x": payload[0], "payload_z": payload[1]}
    energy = {"kinetic": kinetic, "potential": potential}
    A_list = [A[i, j] for i in range(3) for j in range(3)]
    terms = A_list + h + grad + [curvature]
    # dA_dq[9 k + 3 i + j] = dA_ij/dq_k; dh_dq[3 i + k] = dh_i/dq_k (likewise dh_dqd, dgrad_dq).
    partials = (terms + [sp.diff(a, x) for x in q for a in A_list]
                + [sp.diff(h[i], x) for i in range(3) for x in q] + [sp.diff(h[i], x) for i in range(3) for x in qd]
                + [sp.diff(grad[i], x) for i in range(3) for x in q]
                + [sp.diff(curvature, x) for x in q] + [sp.diff(curvature, x) for x in qd])
    # The reference configuration: handle horizontal, the bail pin under the sheave's front edge, so the
    # dipper-side rope leg hangs vertically (the rope-length and crowd references of every FMU).
    reference = [sp.Integer(0), sp.Integer(0), P["sheave_x"] + P["sheave_radius"] - P["saddle_x"]]
    return {"reference": reference, "A": A_list, "h": h, "terms": terms, "partials": partials, "rope": [rope[k] for k in ROPE_OUTPUTS],
            "points": [points[k] for k in POINT_OUTPUTS], "energy": [energy["kinetic"], energy["potential"]]}


# Which arguments each generated function takes, and what it returns; the last field: the C forms, for one state
# ("one") and for LANES states at a time ("lanes": the estimator's bank).
FUNCTIONS = (
    ("reference_configuration", "reference", (), 3,
     "the reference configuration q: handle horizontal, bail pin under the sheave's front edge", ("one",)),
    ("mass_matrix", "A", ("q", "payload"), 9, "A(q, M), row-major 3x3 [kg, kg m, kg m^2]", ("one",)),
    ("bias", "h", ("q", "qd", "payload"), 3, "h(q, q', M): Coriolis/centripetal and gravity, A q'' + h = tau", ("one",)),
    ("rope", "rope", ("q", "qd"), len(ROPE_OUTPUTS), "hoist rope: " + ", ".join(ROPE_OUTPUTS), ("one",)),
    ("points", "points", ("q",), len(POINT_OUTPUTS), "positions [m]: " + ", ".join(POINT_OUTPUTS), ("one",)),
    ("energy", "energy", ("q", "qd", "payload"), 2, "kinetic and potential energy of the links [J]", ("one",)),
    ("dynamics_terms", "terms", ("q", "qd", "payload"), sum(n for _, n in TERM_OUTPUTS),
     "A, h, the rope's grad and curvature in one evaluation, at the SHOVEL_TERM_* offsets", ("one", "lanes")),
    ("dynamics_partials", "partials", ("q", "qd", "payload"), sum(n for _, n in PARTIAL_OUTPUTS),
     "the dynamics terms and their partial derivatives, at the SHOVEL_TERM_* offsets; dA_dq[9 k + 3 i + j] = "
     "dA_ij/dq_k, dh_dq[3 i + k] = dh_i/dq_k (likewise dh_dqd, dgrad_dq)", ("lanes",)),
)


def _offsets(outputs):
    offsets, at = [], 0
    for name, n in outputs:
        offsets.append((name, at))
        at += n
    return offsets


class _CPrinter(C99CodePrinter):
    """C99 with small integer and half-integer powers as products of the base (and of its sqrt): exact
    to the rounding, and no libm pow() call in the estimator's inner loop."""

    def _print_Pow(self, expr):
        exponent = expr.exp
        if exponent.is_Rational and exponent.q in (1, 2) and 0 < abs(exponent.p) <= 12:
            base = self.parenthesize(expr.base, precedence(expr))
            factors = [base] * (abs(exponent.p) // exponent.q)  # x^(p/2) = x^((p-1)/2) sqrt(x)
            if exponent.q == 2:
                factors.append(f"sqrt({self._print(expr.base)})")
            product = "*".join(factors)
            if len(factors) > 1:
                product = f"({product})"
            return f"1.0/{product}" if exponent < 0 else product
        return super()._print_Pow(expr)


def _ccode(expr) -> str:
    return _CPrinter().doprint(expr)


def _uses(expressions, name):
    return any(s.name.startswith(name) for e in expressions for s in e.free_symbols)


def _c_signature(fname: str, args, n_out: int) -> str:
    c_args = ["const ShovelParams *p"] + [
        {"q": "const double q[3]", "qd": "const double qd[3]", "payload": "double payload"}[a] for a in args]
    c_args.append(f"double out[{n_out}]")
    return f"void shovel_{fname}({', '.join(c_args)})"


def _c_function(sig: str, args, subs, reduced) -> list[str]:
    """The C function: the parameters and coordinates it uses as locals, the shared subexpressions, the outputs."""
    lines = [sig, "{"]
    used = {sym.name for sym in set().union(*(e.free_symbols for e in reduced), *(e.free_symbols for _, e in subs))}
    lines += [f"    const double {name} = p->{name};" for name in PARAMETERS if name in used]
    for a in ("q", "qd"):
        if a in args:
            lines += [f"    const double {a}{i} = {a}[{i}];" for i in range(3) if f"{a}{i}" in used]
    lines += [f"    const double {sym} = {_ccode(expr)};" for sym, expr in subs]
    lines += [f"    out[{i}] = {_ccode(expr)};" for i, expr in enumerate(reduced)]
    return lines + ["}", ""]


def _c_lanes_signature(fname: str, args, n_out: int) -> str:
    c_args = ["const ShovelParams *p"] + [
        {"q": "const Lanes q[3]", "qd": "const Lanes qd[3]", "payload": "const double payload_lanes[LANES]"}[a]
        for a in args]
    c_args.append(f"Lanes out[{n_out}]")
    return f"void shovel_{fname}_lanes({', '.join(c_args)})"


def _c_lanes_function(sig: str, args, subs, reduced) -> list[str]:
    """The C function for LANES states: the libm calls of the inputs (sin, cos: not vectorised) in a loop of their
    own, then one loop over the lanes with the arithmetic (sqrt and division vectorise), which the compiler
    vectorises, for the baseline and for AVX2 (LANES_DISPATCH, lanes.h). Any other libm call would keep the loop
    scalar: refused."""
    inputs = {f"{a}{i}" for a in ("q", "qd") if a in args for i in range(3)} | set(PARAMETERS) | {"payload"}
    hoisted = [(sym, expr) for sym, expr in subs
               if isinstance(expr, sp.Function) and {s.name for s in expr.free_symbols} <= inputs]
    hoisted_names = {sym for sym, _ in hoisted}
    rest = [(sym, expr) for sym, expr in subs if sym not in hoisted_names]
    for _, expr in rest + [(None, e) for e in reduced]:
        calls = {type(f).__name__ for f in expr.atoms(sp.Function)}
        if calls:
            raise ValueError(f"{sig}: libm calls {calls} inside the lanes' loop: it would not vectorise")
    used = {sym.name for sym in set().union(*(e.free_symbols for e in reduced), *(e.free_symbols for _, e in subs))}
    lines = [f"FMU_INTERNAL LANES_DISPATCH {sig}", "{"]
    lines += [f"    const double {name} = p->{name};" for name in PARAMETERS if name in used]
    lines += [f"    double {sym}_lanes[LANES];" for sym, _ in hoisted]
    lines.append("    for (int l = 0; l < LANES; l++) {")
    for a in ("q", "qd"):
        if a in args:
            lines += [f"        const double {a}{i} = {a}[{i}][l];" for i in range(3)
                      if f"{a}{i}" in {s.name for _, e in hoisted for s in e.free_symbols}]
    lines += [f"        {sym}_lanes[l] = {_ccode(expr)};" for sym, expr in hoisted]
    lines += ["    }", "    for (int l = 0; l < LANES; l++) {"]
    in_loop = {sym.name for sym in set().union(*(e.free_symbols for e in reduced), *(e.free_symbols for _, e in rest))}
    for a in ("q", "qd"):
        if a in args:
            lines += [f"        const double {a}{i} = {a}[{i}][l];" for i in range(3) if f"{a}{i}" in in_loop]
    if "payload" in in_loop:
        lines.append("        const double payload = payload_lanes[l];")
    for sym, expr in subs:
        value = f"{sym}_lanes[l]" if sym in hoisted_names else _ccode(expr)
        lines.append(f"        const double {sym} = {value};")
    lines += [f"        out[{i}][l] = {_ccode(expr)};" for i, expr in enumerate(reduced)]
    return lines + ["    }", "}", ""]


def _py_function(fname: str, args, doc: str, subs, reduced) -> list[str]:
    lines = [f"def {fname}({', '.join(['p'] + list(args))}):", f'    """{doc}"""']
    lines += [f"    {name} = p[{name!r}]" for name in PARAMETERS]
    if "q" in args:
        lines.append("    q0, q1, q2 = q")
    if "qd" in args:
        lines.append("    qd0, qd1, qd2 = qd")
    lines += [f"    {sym} = {sp.pycode(expr, fully_qualified_modules=False)}" for sym, expr in subs]
    lines.append("    return [" + ", ".join(sp.pycode(e, fully_qualified_modules=False) for e in reduced) + "]")
    return lines + ["", ""]


def generate() -> dict[Path, str]:
    """The generated files' texts."""
    exprs = derive()
    header = [
        "/* Generated by shovelsim.codegen.shovel_model (sympy): do not edit. The planar rope-shovel model;",
        " * q = (swing angle, handle angle, crowd extension), SI units. See shovel_model.py. */",
        "#ifndef LIB_SHOVEL_MODEL_H", "#define LIB_SHOVEL_MODEL_H", "", '#include "fmi/fmu_defs.h"',
        '#include "lib/lanes.h"', "",
        "typedef struct {",
        *[f"    double {name}; /* {doc} */" for name, doc in PARAMETERS.items()],
        "} ShovelParams;", "",
        "/* ShovelParams from any struct with fields of the same names (an FMU's generated Variables). */",
        "#define SHOVEL_PARAMS_FROM(v) ((ShovelParams){ \\",
        *[f"    .{name} = (v)->{name}, \\" for name in PARAMETERS],
        "})", "",
        *[f"#define SHOVEL_ROPE_{k.upper()} {i}" for i, k in enumerate(ROPE_OUTPUTS)],
        *[f"#define SHOVEL_POINT_{k.upper()} {i}" for i, k in enumerate(POINT_OUTPUTS)],
        *[f"#define SHOVEL_TERM_{k.upper()} {i}" for k, i in _offsets(PARTIAL_OUTPUTS)],
        f"#define SHOVEL_TERMS {sum(n for _, n in TERM_OUTPUTS)}",
        f"#define SHOVEL_PARTIALS {sum(n for _, n in PARTIAL_OUTPUTS)}", "",
    ]
    source = ["/* Generated by shovelsim.codegen.shovel_model (sympy): do not edit. */", "#include <math.h>", "",
              '#include "lib/shovel_model.h"', ""]
    py = ['"""Generated by shovelsim.codegen.shovel_model (sympy): do not edit. The planar rope-shovel model;',
          'q = (swing angle, handle angle, crowd extension), SI units; p maps parameter names to values."""',
          "", "from math import acos, atan2, cos, pi, sin, sqrt", "",
          f"PARAMETERS = {tuple(PARAMETERS)!r}", f"ROPE_OUTPUTS = {ROPE_OUTPUTS!r}",
          f"POINT_OUTPUTS = {POINT_OUTPUTS!r}", ""]
    for fname, key, args, n_out, doc, c_forms in FUNCTIONS:
        expressions = exprs[key]
        subs, reduced = sp.cse(expressions, symbols=sp.numbered_symbols("t"), optimizations="basic")
        if "one" in c_forms:
            sig = _c_signature(fname, args, n_out)
            header += [f"/* {doc} */", f"FMU_INTERNAL {sig};"]
            source += _c_function(sig, args, subs, reduced)
        if "lanes" in c_forms:
            sig = _c_lanes_signature(fname, args, n_out)
            header += [f"/* {doc}; for LANES states, out[k][lane] */", f"FMU_INTERNAL {sig};"]
            source += _c_lanes_function(sig, args, subs, reduced)
        py += _py_function(fname, args, doc, subs, reduced)
    header += ["", "#endif", ""]
    return {C_HEADER: "\n".join(header), C_SOURCE: "\n".join(source), PY_MODULE: "\n".join(py).rstrip() + "\n"}


def main() -> int:
    for path, text in generate().items():
        path.write_text(text)
        print(f"wrote {path.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
