"""Pairs of LAPACK calls that XLA:CPU may run at the same time, from a compiled program's HLO text.

jaxlib's batched LAPACK FFI kernels (Cholesky, triangular solve, LU, ...) share one thread pool
(`ParallelBatchMap`); two of them that neither depends on the other can each wait for threads the
other holds, and the program hangs (the opt-in tangent stop of the fit did, at n=2000, D=30, d=6).
`concurrent_lapack_pairs` lists, per HLO computation, the pairs of instructions that contain a
LAPACK call (directly, or through the computations they call: while bodies, fusions, conditionals)
and are not ordered by a data dependency.  An empty list: every LAPACK call of the program runs in
one dependent chain.
"""

from __future__ import annotations

import itertools
import re

_COMP = re.compile(r"^(?:ENTRY )?%?([\w.\-]+) .*\{\s*$")
_INSTR = re.compile(r"^\s*(?:ROOT )?%?([\w.\-]+) = (.*)$")
_CALLED = re.compile(r"(?:to_apply|body|condition|calls|branch_computations|true_computation|false_computation)"
                     r"=\{?([%\w.\-, ]+)\}?")


def _parse(hlo: str) -> dict:
    """{computation: {instruction: (operands, called computations, is a LAPACK call)}}."""
    comps, cur = {}, None
    for line in hlo.splitlines():
        m = None if line.startswith(" ") else _COMP.match(line)
        if m:
            cur = comps.setdefault(m.group(1), {})
            continue
        m = _INSTR.match(line) if cur is not None else None
        if m:
            name, rest = m.group(1), m.group(2).split(", metadata=")[0]
            called = [c.strip().lstrip("%") for g in _CALLED.findall(rest) for c in g.split(",")]
            lapack = "custom-call(" in rest and re.search(r'custom_call_target="[^"]*lapack', rest) is not None
            cur[name] = (set(re.findall(r"%([\w.\-]+)", rest)) - {name}, called, lapack)
    return comps


def concurrent_lapack_pairs(hlo: str) -> list[tuple[str, str, str]]:
    """[(computation, instruction a, instruction b)]: LAPACK-bearing instructions of one computation
    that no data dependency orders."""
    comps = _parse(hlo)
    bears: dict[str, bool] = {}

    def has_lapack(comp: str) -> bool:
        if comp not in bears:
            bears[comp] = False  # recursion guard
            bears[comp] = any(lap or any(has_lapack(c) for c in calls if c in comps)
                              for _, calls, lap in comps[comp].values())
        return bears[comp]

    out = []
    for cname, ins in comps.items():
        anc: dict[str, set] = {}  # HLO text defines operands before their users: one pass, no recursion
        for n, (ops, _, _) in ins.items():
            anc[n] = set().union(*({o} | anc.get(o, set()) for o in ops if o in ins))
        carriers = [n for n, (_, calls, lap) in ins.items() if lap or any(has_lapack(c) for c in calls if c in comps)]
        out += [(cname, a, b) for a, b in itertools.combinations(carriers, 2)
                if a not in anc[b] and b not in anc[a]]
    return out
