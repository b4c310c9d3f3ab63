"""Generate ``cowalk/dynamics/_generated.py``: the orthosis + wearer rigid-body terms by Euler-Lagrange.

The model is the paper's Fig. 7 (Eq. 9-12): a planar chain pinned at the stance ankle, 9 generalised
coordinates ``q = [q_u, q_h^st, q_k^st, q_h^sw, q_k^sw, q_a^st, q_b^st, q_a^sw, q_b^sw]``.

Every body point is written as a sum of "phasors" ``c · e(φ)`` with ``e(φ) = (sin φ, −cos φ)`` (the
downward unit vector turned counter-clockwise by φ) and φ a linear combination of q. Then
``T = ½ Σ m |ṙ|² + ½ Σ I ω²`` gives, exactly, ``M_ij = ∂²T/∂q̇_i∂q̇_j`` as a sum of
``m c_k c_l a_k,i a_l,j cos(φ_k − φ_l)``; the Coriolis-centrifugal vector follows from the Euler-Lagrange
equations through the Christoffel symbols of the symbolic M, and ``G = ∂V/∂q``. ``sympy.cse`` shares
sub-expressions and the printer emits plain float arithmetic that numba compiles.

Usage::

    uv run python tools/generate_dynamics.py          # rewrite the committed module
    uv run python tools/generate_dynamics.py --check  # exit 1 when the committed module is stale
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import sympy as sp
from sympy.printing.pycode import PythonCodePrinter

NUM_DOF = 9
OUTPUT_PATH = Path(__file__).resolve().parents[1] / "cowalk" / "dynamics" / "_generated.py"
LINE_LIMIT = 100
INDENT = "    "

PARAM_LAYOUT: tuple[tuple[str, str], ...] = (
    ("g", "gravity_m_s2"),
    ("m_u", "torso_mass_kg"),
    ("l_uc", "torso_com_distance_m"),
    ("alpha_u", "torso_com_angle_rad"),
    ("I_u", "torso_inertia_kgm2"),
    ("m_t", "thigh_mass_kg"),
    ("l_t", "thigh_length_m"),
    ("l_tc", "thigh_com_distance_m"),
    ("I_t", "thigh_inertia_kgm2"),
    ("m_s", "shank_mass_kg"),
    ("l_s", "shank_length_m"),
    ("l_sc", "shank_com_distance_m"),
    ("I_s", "shank_inertia_kgm2"),
    ("m_hip", "hip_point_mass_kg"),
    ("I_a", "pulley_a_inertia_kgm2"),
    ("I_b", "pulley_b_inertia_kgm2"),
    ("k_a", "belt_a_stiffness_nm_per_rad"),
    ("k_b", "belt_b_stiffness_nm_per_rad"),
    ("gamma_a", "gamma_a"),
    ("gamma_b", "gamma_b"),
    ("mu_a", "pulley_a_coulomb_nm"),
    ("mu_b", "pulley_b_coulomb_nm"),
    ("eta_a", "pulley_a_viscous_nms_per_rad"),
    ("eta_b", "pulley_b_viscous_nms_per_rad"),
    ("kappa", "friction_tanh_gain_s_per_rad"),
    ("eta_h", "hip_viscous_nms_per_rad"),
    ("eta_k", "knee_viscous_nms_per_rad"),
)
"""(symbol, field name) of every entry of the flat parameter array, in order."""

BODY_NAMES = ("torso", "thigh_stance", "shank_stance", "thigh_swing", "shank_swing", "hip_point")
POINT_NAMES = ("hip", "knee_stance", "knee_swing", "ankle_swing")

SYMBOLS = {symbol: sp.Symbol(symbol, real=True) for symbol, _ in PARAM_LAYOUT}
Q = sp.symbols(f"q0:{NUM_DOF}", real=True)
QD = sp.symbols(f"qd0:{NUM_DOF}", real=True)


@dataclass(frozen=True)
class Phasor:
    """One term ``coef · e(angle)`` of a body point's position; ``rates`` = ∂angle/∂q (constants)."""

    coef: sp.Expr
    angle: sp.Expr
    rates: tuple[int, ...]


def _rates(*pairs: tuple[int, int]) -> tuple[int, ...]:
    out = [0] * NUM_DOF
    for index, value in pairs:
        out[index] = value
    return tuple(out)


def _segment_angles() -> dict[str, tuple[sp.Expr, tuple[int, ...]]]:
    """Absolute angles (counter-clockwise, zero upright) and their rate vectors, Eq. 2-3."""
    q = Q
    return {
        "torso": (q[0], _rates((0, 1))),
        "thigh_stance": (q[0] + q[1], _rates((0, 1), (1, 1))),
        "shank_stance": (q[0] + q[1] - q[2], _rates((0, 1), (1, 1), (2, -1))),
        "thigh_swing": (q[0] + q[3], _rates((0, 1), (3, 1))),
        "shank_swing": (q[0] + q[3] - q[4], _rates((0, 1), (3, 1), (4, -1))),
    }


def _points() -> tuple[dict[str, list[Phasor]], dict[str, list[Phasor]]]:
    """Joint points and body centres of mass as phasor sums; the stance ankle is the origin."""
    s = SYMBOLS
    ang = _segment_angles()

    def term(coef: sp.Expr, segment: str, offset: sp.Expr | None = None) -> Phasor:
        angle, rates = ang[segment]
        return Phasor(coef, angle if offset is None else angle + offset, rates)

    knee_stance = [term(-s["l_s"], "shank_stance")]
    hip = [*knee_stance, term(-s["l_t"], "thigh_stance")]
    knee_swing = [*hip, term(s["l_t"], "thigh_swing")]
    ankle_swing = [*knee_swing, term(s["l_s"], "shank_swing")]
    points = {
        "hip": hip,
        "knee_stance": knee_stance,
        "knee_swing": knee_swing,
        "ankle_swing": ankle_swing,
    }
    # The torso COM lies l_uc from the hip along the torso axis turned by α_u (Table 2); the
    # torso axis points up, i.e. along -e(θ_u).
    coms = {
        "torso": [*hip, term(-s["l_uc"], "torso", s["alpha_u"])],
        "thigh_stance": [*hip, term(s["l_tc"], "thigh_stance")],
        "shank_stance": [*knee_stance, term(s["l_sc"], "shank_stance")],
        "thigh_swing": [*hip, term(s["l_tc"], "thigh_swing")],
        "shank_swing": [*knee_swing, term(s["l_sc"], "shank_swing")],
        "hip_point": hip,
    }
    return points, coms


def _position(phasors: Sequence[Phasor]) -> tuple[sp.Expr, sp.Expr]:
    x = sp.Add(*(p.coef * sp.sin(p.angle) for p in phasors))
    y = sp.Add(*(-p.coef * sp.cos(p.angle) for p in phasors))
    return x, y


def _jacobian(phasors: Sequence[Phasor]) -> list[tuple[sp.Expr, sp.Expr]]:
    """Columns ∂r/∂q_i: each phasor contributes ``coef · rate_i · (cos φ, sin φ)``."""
    columns = []
    for i in range(NUM_DOF):
        terms = [p for p in phasors if p.rates[i] != 0]
        dx = sp.Add(*(p.coef * p.rates[i] * sp.cos(p.angle) for p in terms))
        dy = sp.Add(*(p.coef * p.rates[i] * sp.sin(p.angle) for p in terms))
        columns.append((dx, dy))
    return columns


def _translational_mass_matrix(mass: sp.Expr, phasors: Sequence[Phasor]) -> sp.Matrix:
    """``m Jᵀ J`` with ``e⊥(φ_k)·e⊥(φ_l) = cos(φ_k − φ_l)``, exact and already simplified."""
    out = sp.zeros(NUM_DOF, NUM_DOF)
    for pk in phasors:
        for pl in phasors:
            cos_kl = sp.cos(sp.expand(pk.angle - pl.angle))
            for i in range(NUM_DOF):
                if pk.rates[i] == 0:
                    continue
                for j in range(NUM_DOF):
                    if pl.rates[j] != 0:
                        out[i, j] += mass * pk.coef * pl.coef * pk.rates[i] * pl.rates[j] * cos_kl
    return out


def _rotational_mass_matrix(inertia: sp.Expr, rates: Sequence[int]) -> sp.Matrix:
    w = sp.Matrix([rates])
    return inertia * (w.T * w)


@dataclass(frozen=True)
class Model:
    """Symbolic terms of ``M q̈ + c + G = τ`` (belts and friction are added by hand, Eq. 10)."""

    mass_matrix: sp.Matrix
    coriolis: list[sp.Expr]
    gravity: list[sp.Expr]
    potential: sp.Expr
    com_positions: list[tuple[sp.Expr, sp.Expr]]
    com_jacobians: list[list[tuple[sp.Expr, sp.Expr]]]
    point_positions: list[tuple[sp.Expr, sp.Expr]]
    swing_ankle_jacobian: list[tuple[sp.Expr, sp.Expr]]


def build_model() -> Model:
    """Derive M(q), the Coriolis-centrifugal vector c(q, q̇), G(q) and V(q) (Eq. 10)."""
    s = SYMBOLS
    points, coms = _points()
    ang = _segment_angles()
    masses = {
        "torso": (s["m_u"], s["I_u"]),
        "thigh_stance": (s["m_t"], s["I_t"]),
        "shank_stance": (s["m_s"], s["I_s"]),
        "thigh_swing": (s["m_t"], s["I_t"]),
        "shank_swing": (s["m_s"], s["I_s"]),
    }
    mass_matrix = sp.zeros(NUM_DOF, NUM_DOF)
    potential = sp.Integer(0)
    for name in BODY_NAMES:
        mass = s["m_hip"] if name == "hip_point" else masses[name][0]
        mass_matrix += _translational_mass_matrix(mass, coms[name])
        potential += s["g"] * mass * _position(coms[name])[1]
        if name != "hip_point":
            mass_matrix += _rotational_mass_matrix(masses[name][1], ang[name][1])
    # Pulleys A, B of both legs turn about the hip axis at θ_u + q_p (Eq. 3).
    for index, inertia in zip(range(5, 9), ("I_a", "I_b", "I_a", "I_b"), strict=True):
        mass_matrix += _rotational_mass_matrix(s[inertia], _rates((0, 1), (index, 1)))
    mass_matrix = mass_matrix.applyfunc(sp.expand)

    # Euler-Lagrange: c_i = Σ_jk (∂M_ij/∂q_k − ½ ∂M_jk/∂q_i) q̇_j q̇_k (Christoffel symbols).
    d_mass = [mass_matrix.diff(Q[k]) for k in range(NUM_DOF)]
    coriolis = []
    for i in range(NUM_DOF):
        total = sp.Integer(0)
        for j in range(NUM_DOF):
            for k in range(NUM_DOF):
                gamma = d_mass[k][i, j] - sp.Rational(1, 2) * d_mass[i][j, k]
                if gamma != 0:
                    total += gamma * QD[j] * QD[k]
        coriolis.append(sp.collect(sp.expand(total), QD))
    gravity = [sp.expand(sp.diff(potential, Q[i])) for i in range(NUM_DOF)]
    return Model(
        mass_matrix=mass_matrix,
        coriolis=coriolis,
        gravity=gravity,
        potential=sp.expand(potential),
        com_positions=[_position(coms[name]) for name in BODY_NAMES],
        com_jacobians=[_jacobian(coms[name]) for name in BODY_NAMES],
        point_positions=[_position(points[name]) for name in POINT_NAMES],
        swing_ankle_jacobian=_jacobian(points["ankle_swing"]),
    )


class _Printer(PythonCodePrinter):
    """Plain ``math.*`` float code; integer powers as products (numba compiles both, this is faster)."""

    def _print_Pow(self, expr: sp.Pow, rational: bool = False) -> str:
        base, exponent = expr.args
        if exponent == 2:
            text = self.parenthesize(base, 100)
            return f"{text}*{text}"
        return str(super()._print_Pow(expr, rational=rational))


_PRINTER = _Printer({"standard": "python3"})


def _code(expr: sp.Expr) -> str:
    return str(_PRINTER.doprint(expr))


class _Emitter:
    """Writes assignments, splitting any that would pass the line limit into accumulations."""

    def __init__(self, prefix: str) -> None:
        self.lines: list[str] = []
        self._prefix = prefix
        self._count = 0

    def fresh(self) -> str:
        self._count += 1
        return f"{self._prefix}{self._count}"

    def assign(self, target: str, expr: sp.Expr) -> None:
        text = f"{target} = {_code(expr)}"
        if len(INDENT) + len(text) <= LINE_LIMIT:
            self.lines.append(text)
            return
        if not (expr.is_Add or expr.is_Mul):
            name = self.fresh()
            self.assign(name, expr.args[0])
            self.assign(target, expr.func(sp.Symbol(name), *expr.args[1:]))
            return
        budget = LINE_LIMIT - len(INDENT) - len(target) - 4
        args = []
        for arg in expr.args:
            if len(_code(arg)) > budget // 2:
                name = self.fresh()
                self.assign(name, arg)
                args.append(sp.Symbol(name))
            else:
                args.append(arg)
        joiner, accumulate = (sp.Add, "+=") if expr.is_Add else (sp.Mul, "*=")
        chunks: list[list[sp.Expr]] = [[]]
        for arg in args:
            if chunks[-1] and len(_code(joiner(*chunks[-1], arg))) > budget:
                chunks.append([])
            chunks[-1].append(arg)
        self.lines.append(f"{target} = {_code(joiner(*chunks[0]))}")
        self.lines.extend(f"{target} {accumulate} {_code(joiner(*chunk))}" for chunk in chunks[1:])


def _function(
    name: str,
    args: str,
    returns: str,
    doc: str,
    outputs: list[tuple[str, sp.Expr]],
    *,
    footer: Sequence[str] = (),
    header: Sequence[str] = (),
) -> str:
    """One numba function assigning each ``(target, expr)`` with shared sub-expressions."""
    replacements, reduced = sp.cse([expr for _, expr in outputs], symbols=sp.numbered_symbols("x"))
    free: set[sp.Symbol] = set()
    for _, sub in replacements:
        free |= sub.free_symbols
    for expr in reduced:
        free |= expr.free_symbols
    lines = [f'"""{doc}"""']
    for index, q in enumerate(Q):
        if q in free:
            lines.append(f"{q} = q[{index}]")
    for index, qd in enumerate(QD):
        if qd in free:
            lines.append(f"{qd} = qd[{index}]")
    for index, (symbol, _) in enumerate(PARAM_LAYOUT):
        if SYMBOLS[symbol] in free:
            lines.append(f"{symbol} = p[{index}]")
    lines.extend(header)
    emitter = _Emitter(f"{name}_t")
    for sym, sub in replacements:
        emitter.assign(str(sym), sub)
    for (target, _), expr in zip(outputs, reduced, strict=True):
        emitter.assign(target, expr)
    lines.extend(emitter.lines)
    lines.extend(footer)
    body = "\n".join(INDENT + line for line in lines)
    # ruff's PLR0915 allows 50 statements; generated straight-line code has more by nature.
    noqa = "  # noqa: PLR0915" if len(lines) > 50 else ""
    signature = f"def {name}({args}) -> {returns}:{noqa}"
    if len(signature) > LINE_LIMIT:
        wrapped = "".join(f"{INDENT}{arg.strip()},\n" for arg in args.split(","))
        signature = f"def {name}({noqa}\n{wrapped}) -> {returns}:"
    return f"@njit\n{signature}\n{body}\n"


def _matrix_outputs(mass_matrix: sp.Matrix, target: str) -> list[tuple[str, sp.Expr]]:
    return [(f"{target}[{i}, {j}]", mass_matrix[i, j]) for i in range(NUM_DOF) for j in range(i, NUM_DOF)]


def _symmetrise(target: str) -> list[str]:
    return [f"{target}[{j}, {i}] = {target}[{i}, {j}]" for i in range(NUM_DOF) for j in range(i + 1, NUM_DOF)]


_HEADER = '''# fmt: off
"""Generated by tools/generate_dynamics.py: Euler-Lagrange terms of paper Eq. 9-12. Do not edit.

Coordinates ``q = [q_u, q_h^st, q_k^st, q_h^sw, q_k^sw, q_a^st, q_b^st, q_a^sw, q_b^sw]`` in rad;
``p`` is the flat parameter array laid out as ``PARAM_NAMES``. Regenerate with
``uv run python tools/generate_dynamics.py``; a test fails when this file is stale.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from cowalk.dynamics._jit import njit

FloatArray = npt.NDArray[np.float64]

'''


def render(model: Model) -> str:
    """The whole generated module as text (deterministic)."""
    names = "".join(f'    "{field}",\n' for _, field in PARAM_LAYOUT)
    bodies = "".join(f'    "{body}",\n' for body in BODY_NAMES)
    points = "".join(f'    "{point}",\n' for point in POINT_NAMES)
    constants = (
        f"NUM_DOF = {NUM_DOF}\n"
        f"NUM_PARAMS = {len(PARAM_LAYOUT)}\n"
        f"PARAM_NAMES: tuple[str, ...] = (\n{names})\n"
        '"""Field names of the flat parameter array ``p``, in order."""\n'
        f"BODY_NAMES: tuple[str, ...] = (\n{bodies})\n"
        '"""Bodies whose centres of mass ``body_com_positions`` returns, in order."""\n'
        f"POINT_NAMES: tuple[str, ...] = (\n{points})\n"
        '"""Points ``point_positions`` returns, in order (the stance ankle is the origin)."""\n'
    )
    parts = [_HEADER.rstrip("\n") + "\n\n" + constants]
    qq = "q: FloatArray, p: FloatArray"
    qqd = "q: FloatArray, qd: FloatArray, p: FloatArray"
    parts.append(
        _function(
            "fill_mass_matrix",
            f"{qq}, out: FloatArray",
            "None",
            "Write M(q) (Eq. 10), 9x9 in kg·m², into ``out``.",
            _matrix_outputs(model.mass_matrix, "out"),
            footer=_symmetrise("out"),
        )
    )
    parts.append(
        _function(
            "fill_mass_matrix_and_bias",
            f"{qqd}, mass_out: FloatArray, bias_out: FloatArray",
            "None",
            "Write M(q) into ``mass_out`` and c(q, q̇) + G(q) in N·m into ``bias_out`` (Eq. 10).",
            _matrix_outputs(model.mass_matrix, "mass_out")
            + [(f"bias_out[{i}]", model.coriolis[i] + model.gravity[i]) for i in range(NUM_DOF)],
            footer=_symmetrise("mass_out"),
        )
    )
    parts.append(
        _function(
            "fill_coriolis",
            f"{qqd}, out: FloatArray",
            "None",
            "Write the Coriolis-centrifugal vector C(q, q̇) q̇ (Eq. 10), N·m, into ``out``.",
            [(f"out[{i}]", model.coriolis[i]) for i in range(NUM_DOF)],
        )
    )
    parts.append(
        _function(
            "fill_gravity",
            f"{qq}, out: FloatArray",
            "None",
            "Write G(q) = ∂V_g/∂q (Eq. 10), N·m, into ``out``.",
            [(f"out[{i}]", model.gravity[i]) for i in range(NUM_DOF)],
        )
    )
    parts.append(
        _function(
            "gravity_potential",
            qq,
            "float",
            "Gravitational potential V_g(q) in J, zero datum at the stance ankle.",
            [("value", model.potential)],
            footer=["return float(value)"],
        )
    )
    com_outputs = []
    for b, (x, y) in enumerate(model.com_positions):
        com_outputs += [(f"out[{b}, 0]", x), (f"out[{b}, 1]", y)]
    parts.append(
        _function(
            "body_com_positions",
            qq,
            "FloatArray",
            "Centres of mass of ``BODY_NAMES`` in m, (6, 2) [x forward, y up].",
            com_outputs,
            header=[f"out = np.zeros(({len(BODY_NAMES)}, 2))"],
            footer=["return out"],
        )
    )
    jac_outputs = []
    for b, columns in enumerate(model.com_jacobians):
        for i, (dx, dy) in enumerate(columns):
            jac_outputs += [(f"out[{b}, 0, {i}]", dx), (f"out[{b}, 1, {i}]", dy)]
    jac_outputs = [(t, e) for t, e in jac_outputs if e != 0]
    parts.append(
        _function(
            "body_com_jacobians",
            qq,
            "FloatArray",
            "∂(centre of mass)/∂q of ``BODY_NAMES``, (6, 2, 9) in m/rad.",
            jac_outputs,
            header=[f"out = np.zeros(({len(BODY_NAMES)}, 2, {NUM_DOF}))"],
            footer=["return out"],
        )
    )
    point_outputs = []
    for k, (x, y) in enumerate(model.point_positions):
        point_outputs += [(f"out[{k}, 0]", x), (f"out[{k}, 1]", y)]
    parts.append(
        _function(
            "point_positions",
            qq,
            "FloatArray",
            "Positions of ``POINT_NAMES`` in m, (4, 2) [x forward, y up].",
            point_outputs,
            header=[f"out = np.zeros(({len(POINT_NAMES)}, 2))"],
            footer=["return out"],
        )
    )
    ankle_outputs = []
    for i, (dx, dy) in enumerate(model.swing_ankle_jacobian):
        ankle_outputs += [(f"out[0, {i}]", dx), (f"out[1, {i}]", dy)]
    ankle_outputs = [(t, e) for t, e in ankle_outputs if e != 0]
    parts.append(
        _function(
            "swing_ankle_jacobian",
            qq,
            "FloatArray",
            "∂(swing ankle position)/∂q, (2, 9) in m/rad.",
            ankle_outputs,
            header=[f"out = np.zeros((2, {NUM_DOF}))"],
            footer=["return out"],
        )
    )
    return "\n\n".join(parts).rstrip("\n") + "\n"


def generate() -> str:
    """Derive the model and render the module text."""
    return render(build_model())


def main(argv: Sequence[str] | None = None) -> int:
    """Write (or, with ``--check``, compare) the generated module; returns the exit status."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="fail when the file is stale")
    args = parser.parse_args(argv)
    text = generate()
    if args.check:
        current = OUTPUT_PATH.read_text(encoding="utf-8") if OUTPUT_PATH.exists() else ""
        if current != text:
            sys.stderr.write(f"{OUTPUT_PATH} is stale: run tools/generate_dynamics.py\n")
            return 1
        return 0
    OUTPUT_PATH.write_text(text, encoding="utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
