"""The initial guess of a re-plan: the previous solution shifted in time.

A re-plan of the rest of a motion starts ``elapsed`` seconds into a phase of a previous plan.
Its decision variables (proposed formulation, ``docs/planner.md``) get the previous plan's
values at the same absolute times:

* the current phase's GRF and swing Bézier curves: the part of the old curve after the elapsed
  time, exactly (de Casteljau subdivision), and its remaining duration;
* node states: the old node states interpolated at the new node times;
* later phases, their durations, curves and nodes, and the touchdown impacts: unchanged;
* multipliers (:func:`shifted_multipliers`): those of the previous solve's blocks of the same
  name, phase indices shifted.
"""
from __future__ import annotations

import re
from typing import Any, Sequence

import numpy as np

from bezier_leap import bezier
from bezier_leap.plan import Phase, Plan
from planner_node.formulation.nlp import NlpLayout
from planner_node.formulation.transcription import Transcription, stance_coordinates


def _tail(coeffs: np.ndarray, s: float) -> np.ndarray:
    """The part of a Bézier curve after normalized time s, on its own [0, 1]."""
    if s <= 0.0:
        return np.asarray(coeffs, dtype=float)
    return np.asarray(bezier.subdivide(np.asarray(coeffs, dtype=float), min(s, 1.0))[1], dtype=float).ravel()


def _resize(coeffs: np.ndarray, n: int) -> np.ndarray:
    """``coeffs`` as n control points (the same curve when n is higher by degree elevation; else
    sampled and refitted), for a previous plan of another degree."""
    c = np.asarray(coeffs, dtype=float)
    if len(c) == n:
        return c
    if len(c) < n:
        return np.asarray(bezier.elevate(c, n - len(c)), dtype=float).ravel()
    s = np.linspace(0.0, 1.0, 4 * n)
    A = np.vstack([bezier.bernstein_basis(n - 1, si) for si in s])
    return np.linalg.lstsq(A, bezier.evaluate(c, s, 1.0), rcond=None)[0]


def _node_state(ph: Phase, t_abs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The old plan's node states of phase ``ph`` interpolated at absolute times (n,) -> (n, 7)."""
    t = np.clip(t_abs, ph.node_t[0], ph.node_t[-1])
    q = np.column_stack([np.interp(t, ph.node_t, ph.node_q[:, j]) for j in range(7)])
    dq = np.column_stack([np.interp(t, ph.node_t, ph.node_dq[:, j]) for j in range(7)])
    return q, dq


_BLOCKS: dict[int, tuple[NlpLayout, dict[str, Any]]] = {}


def _blocks(layout: NlpLayout) -> dict[str, Any]:
    """The layout's variable blocks by name (made once per layout)."""
    entry = _BLOCKS.get(id(layout))
    if entry is None or entry[0] is not layout:
        if len(_BLOCKS) > 256:
            _BLOCKS.clear()
        entry = _BLOCKS[id(layout)] = (layout, {b.name: b for b in layout.variables})
    return entry[1]


def shifted_guess(layout: NlpLayout, tr: Transcription, guess: np.ndarray, plan: Plan, first: int,
                  elapsed_s: float) -> np.ndarray:
    """The variables ``x`` (a copy of ``guess`` with every block the plan determines filled in)
    for the re-plan transcribed in ``tr``, whose phase k is the plan's phase ``first + k`` and
    starts ``elapsed_s`` [s] into that phase."""
    x = np.array(guess, dtype=float)
    names = _blocks(layout)

    def put(name: str, value: Any) -> None:
        b = names.get(name)
        if b is not None:
            x[b.offset:b.offset + b.size] = value  # a scalar or b.size values

    for ph in tr.phases:
        k = ph.index
        if first + k >= len(plan.phases):
            break
        old = plan.phases[first + k]
        e = min(max(elapsed_s, 0.0), old.duration) if k == 0 else 0.0
        s = e / old.duration
        T = max(old.duration - e, 1e-3)
        put(f"T[{k}]", T)
        for f in ph.stance:
            if f in old.grf:
                M1 = ph.grf_coeffs[f][0].numel()
                put(f"grf[{k}].{f}.fx", _resize(_tail(old.grf[f].fx, s), M1))
                put(f"grf[{k}].{f}.fz", _resize(_tail(old.grf[f].fz, s), M1))
        for j, b in ph.swing.items():
            if j in old.swing:
                put(f"swing[{k}].{j}", _resize(_tail(old.swing[j], s), b.numel()))
        if len(old.node_t) >= 2:
            n = len(ph.nodes)
            t_new = old.t_start + e + np.linspace(0.0, T, n)
            q, dq = _node_state(old, t_new)
            st = list(stance_coordinates(ph.type))
            qs, dqs = q[:, st], dq[:, st]
            for i in range(1, n):
                put(f"q[{k}][{i}]", qs[i])
                put(f"dq[{k}][{i}]", dqs[i])
            if k > 0:
                put(f"dq_impact[{k}]", old.node_dq[0, 2:])
        for f, lam in old.extra.get("impulse", {}).items():
            if k > 0:
                put(f"impulse[{k}].{f}", np.asarray(lam))
    return x


_PHASE_NAME = re.compile(r"^((?:bounds:)?[A-Za-z_]+)\[(\d+)\](.*)$")


_NODE_NAME = re.compile(r"^((?:bounds:)?[A-Za-z_]+)\[0\]\[(\d+)\](.*)$")


def _source_name(name: str, shift: int, node_of: tuple[int, ...] | None) -> str:
    """The name of the previous solution's block that a block of the new layout starts from:
    phase k is the previous phase k + shift; a node i of the new first phase is the previous
    node ``node_of[i]`` (the one nearest in time), if given."""
    if node_of is not None:
        m = _NODE_NAME.match(name)
        if m is not None and int(m.group(2)) < len(node_of):
            return f"{m.group(1)}[{shift}][{node_of[int(m.group(2))]}]{m.group(3)}"
    m = _PHASE_NAME.match(name)
    if m is None:
        return name
    return f"{m.group(1)}[{int(m.group(2)) + shift}]{m.group(3)}"


def _index_map(src: Sequence[Any], dst: Sequence[Any], shift: int,
               node_of: tuple[int, ...] | None) -> tuple[np.ndarray, np.ndarray]:
    """(destination, source) indices of the entries of corresponding same-sized blocks."""
    by_name = {b.name: b for b in src}
    d_idx: list[int] = []
    s_idx: list[int] = []
    for d in dst:
        b = by_name.get(_source_name(d.name, shift, node_of))
        if b is not None and d.size == b.size:
            d_idx.extend(range(d.offset, d.offset + d.size))
            s_idx.extend(range(b.offset, b.offset + b.size))
    return np.asarray(d_idx, dtype=int), np.asarray(s_idx, dtype=int)


#: (id(src layout), id(dst layout), shift, node map) -> index maps of x and g; layouts live as
#: long as the planner's built problems, a map is made once per pair and node map
_MAPS: dict[tuple, tuple[Any, Any, tuple[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]] = {}


def nearest_nodes(n_nodes: int, duration: float, elapsed_s: float) -> tuple[int, ...]:
    """For the n_nodes nodes of a first phase that starts ``elapsed_s`` [s] into a previous phase
    of ``duration`` [s] with as many nodes: the previous node nearest in time to each new one
    (at least 1: node 0 has no node rows)."""
    if n_nodes < 2 or duration <= 0.0:
        return tuple(range(n_nodes))
    e = min(max(elapsed_s, 0.0), duration)
    t = e + np.linspace(0.0, 1.0, n_nodes) * (duration - e)
    return tuple(int(j) for j in np.clip(np.rint(t / duration * (n_nodes - 1)), 1, n_nodes - 1))


def shifted_multipliers(src: NlpLayout, lam_x: np.ndarray, lam_g: np.ndarray, dst: NlpLayout,
                        shift: int, node_of: tuple[int, ...] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The multipliers of a previous solution (of layout ``src``) for the layout ``dst`` whose
    phase k is ``src``'s phase k + ``shift``: each named variable and constraint block takes
    the values of the corresponding block of the same size (zero where there is none); the node
    blocks of the first phase those of the previous node ``node_of[i]`` (see :func:`nearest_nodes`)."""
    key = (id(src), id(dst), shift, node_of)
    entry = _MAPS.get(key)
    if entry is None or entry[0] is not src or entry[1] is not dst:
        if len(_MAPS) > 256:
            _MAPS.clear()
        entry = _MAPS[key] = (src, dst, _index_map(src.variables, dst.variables, shift, node_of),
                              _index_map(src.constraints, dst.constraints, shift, node_of))
    (dx, sx), (dg, sg) = entry[2], entry[3]
    out_x, out_g = np.zeros(dst.n_x), np.zeros(dst.n_g)
    out_x[dx] = np.asarray(lam_x)[sx]
    out_g[dg] = np.asarray(lam_g)[sg]
    return out_x, out_g
