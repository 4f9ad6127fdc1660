"""Text and JSON renderings of comparisons, and the REPORT.md of `demfat reproduce`."""

import json
import math


def _pct(x):
    return f"{100 * x:+.2f}%" if math.isfinite(x) else "n/a"


def comparison_table(comp, dem_label="DEM", ref_label=None) -> str:
    """The a/b table of one comparison and its summary line."""
    ref = ref_label or comp.reference
    a_name = f"a/{comp.ref_name}"
    lines = [f"{comp.name} ({comp.path}): {dem_label} against {ref}",
             f"  {a_name:>5} {'N ' + dem_label:>14} {'N ' + ref[:10]:>14} {'dN/N':>9}   "
             f"{'d0/d ' + dem_label:>12} {'d0/d ' + ref[:10]:>16} {'diff':>8}"]
    for r in comp.rows:
        lines.append(f"  {r.a_rel:5.2f} {r.n_dem:14.6g} {r.n_ref:14.6g} {_pct(r.dn_rel):>9}   "
                     f"{r.ratio_dem:12.4f} {r.ratio_ref:16.4f} {r.dratio:+8.4f}")
    lines.append(summary_line(comp))
    if getattr(comp, "note", ""):
        lines.append(f"  {comp.note}")
    return "\n".join(lines)


def summary_line(comp) -> str:
    if not comp.rows:
        return f"  summary {comp.name}: no a/b of the table inside the run's crack range"
    worst_n = max(comp.rows, key=lambda r: abs(r.dn_rel))
    worst_r = max(comp.rows, key=lambda r: abs(r.dratio))
    return (f"  summary {comp.name} vs {comp.reference}: max |dN/N| = "
            f"{100 * abs(worst_n.dn_rel):.2f}% (a/{comp.ref_name} = {worst_n.a_rel:.2f}), max "
            f"|d ratio| = {abs(worst_r.dratio):.4f} (a/{comp.ref_name} = {worst_r.a_rel:.2f})")


def to_json(items) -> str:
    return json.dumps(items, indent=2, allow_nan=True)


def g_table_text(cc) -> str:
    """The lattice's G (compliance jump per broken contact) against K^2/E of the LEFM formula
    at the contact's middle a + d/2."""
    from demfat.compare import g_table

    rows = g_table(cc)
    if not rows:
        return "  G lattice / K^2/E formula: no contact of the table inside the path"
    lines = ["  G lattice (compliance jump) / K^2/E formula at a + d/2:",
             f"  {'a/ref':>6} {'G lattice':>12} {'G formula':>12} {'ratio':>8}"]
    lines += [f"  {x:6.3f} {g:12.5g} {gf:12.5g} {r:8.4f}" for x, g, gf, r in rows]
    ratios = [r for *_, r in rows]
    lines.append(f"  G ratio {min(ratios):.4f} to {max(ratios):.4f} for a/ref "
                 f"{rows[0][0]:.3f} to {rows[-1][0]:.3f}")
    return "\n".join(lines)
