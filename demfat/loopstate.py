"""The state the fatigue loop carries from one step to the next, as named arrays: what a result
keeps under /state so that `demfat run --resume` continues a run bit for bit (docs/results.md).

It is taken between two steps, after any tip move (``fatigue._Loop.checkpoint``): the tips'
arrays (``demfat.tips.TipState``), their crack paths, the consistent scheme's next step size,
where each tip started (the through test), the tip-move counters and the solver's own state
(``Solver.checkpoint``). Everything else the loop uses is derived from these and the case: the
block of a loading spectrum from N, the owner of each broken bond from the paths.
"""

import numpy as np

#: TipState arrays stored as they are.
TIP_ARRAYS = ("tips", "state", "counters", "directions", "base", "ell", "fresh", "p_init",
              "g_init", "p_secant", "g_secant", "partial", "d_init")
#: TipState lists of one list per tip, stored flat with the count of each tip.
TIP_LISTS = {"paths": np.int64, "lengths": np.float64, "contact_steps": np.int64}


def capture(loop, rows: int) -> tuple[dict, dict]:
    """(arrays, attributes) of the loop's state after ``rows`` history rows."""
    t = loop.t
    arrays = {f"tips/{k}": np.array(getattr(t, k)) for k in TIP_ARRAYS}
    for name, dtype in TIP_LISTS.items():
        lists = getattr(t, name)
        arrays[f"tips/{name}"] = np.array([v for p in lists for v in p], dtype)
        arrays[f"tips/{name}_count"] = np.array([len(p) for p in lists], np.int64)
    arrays["loop/starts"] = loop.fronts.starts.copy()
    arrays.update({f"solver/{k}": v for k, v in loop.solver.checkpoint().items()})
    attrs = dict(rows=int(rows), dn_next=float(loop.consistent.dn_next),
                 tip_moves=int(loop.tip_moves), tip_move_time=float(loop.tip_move_time),
                 last_report=int(loop.last_report), solver=loop.solver.name,
                 **{f"initial_tip_{k}": v for k, v in t.initial_tip.items()})
    return arrays, attrs


def restore(loop, arrays: dict, attrs: dict) -> None:
    """Put a freshly built loop (the same case's specimen and solver) in a captured state."""
    t = loop.t
    for k in TIP_ARRAYS:
        value = np.asarray(arrays[f"tips/{k}"])
        current = getattr(t, k)
        if value.shape != np.shape(current):
            raise ValueError(f"/state/tips/{k} has shape {value.shape}, the case's "
                             f"{np.shape(current)}")
        setattr(t, k, value.astype(np.asarray(current).dtype).copy())
    for name, dtype in TIP_LISTS.items():
        flat, counts = arrays[f"tips/{name}"], arrays[f"tips/{name}_count"]
        ends = np.cumsum(counts)
        setattr(t, name, [[dtype(v).item() for v in flat[e - c:e]]
                          for c, e in zip(counts, ends)])
    t.initial_tip = {k[len("initial_tip_"):]: v for k, v in attrs.items()
                     if k.startswith("initial_tip_")}
    fronts = loop.fronts
    fronts.starts[...] = arrays["loop/starts"]
    for k, path in enumerate(t.paths):
        fronts.owner[np.asarray(path, np.int64)] = fronts.tip_crack[k]
    loop.consistent.dn_next = float(attrs["dn_next"])
    loop.tip_moves, loop.tip_move_time = int(attrs["tip_moves"]), float(attrs["tip_move_time"])
    loop.last_report = int(attrs["last_report"])
    loop.solver.restore({k[len("solver/"):]: v for k, v in arrays.items()
                         if k.startswith("solver/")})
