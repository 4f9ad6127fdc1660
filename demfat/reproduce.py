"""`demfat reproduce plate|beam|all`: the paper's Sec. 4.1 and 4.2 from scratch, into one
folder.

Runs the three plates (in parallel processes when jobs > 1) or the beam, compares each with
the theory and with the lattice's compliance, draws the figures and writes REPORT.md.
"""

import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from demfat import __version__
from demfat.compare import compare_compliance, compare_theory, result_case
from demfat.errors import DemfatError
from demfat.files import writable_folder, write_text
from demfat.compare import g_table
from demfat.paper import PLATE_DIAMETERS_MM, beam_case_text, plate_case_text
from demfat.plotting import make_figures
from demfat.report import comparison_table, g_table_text
from demfat.results import open_result


def _run(case_file: Path, out: Path):
    start = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "demfat", "run", str(case_file), "-o",
                           str(out), "--force", "--quiet"], capture_output=True, text=True)
    if proc.returncode != 0:
        raise DemfatError(f"{case_file}: run failed: {proc.stderr.strip().splitlines()[-1:]}")
    return time.perf_counter() - start


def reproduce_plate(out_dir, jobs=2, log=print) -> Path:
    """Run, compare and plot the three plates; returns the path of REPORT.md."""
    out_dir = Path(out_dir)
    writable_folder(out_dir / "cases", "reproduction")
    start = time.perf_counter()
    cases = []
    for d in PLATE_DIAMETERS_MM:
        f = out_dir / "cases" / f"plate_d{d}.toml"
        write_text(f, plate_case_text(d))
        cases.append((f, out_dir / f"plate_d{d}.h5"))
    log(f"running {len(cases)} plates with {jobs} job(s) ...")
    with ThreadPoolExecutor(max_workers=max(1, jobs)) as pool:
        walls = list(pool.map(lambda c: _run(*c), cases))
    results = [open_result(out) for _, out in cases]
    theory = [compare_theory(r) for r in results]
    compliance = [compare_compliance(r) for r in results]
    results = [open_result(out) for _, out in cases]  # with /theory and /compliance
    figures = make_figures(results, out_dir=out_dir / "figures")
    total = time.perf_counter() - start
    report = out_dir / "REPORT.md"
    write_text(report, _report(results, theory, compliance, figures, walls, total, jobs,
                               out_dir))
    log(f"wrote {report} ({total:.1f} s)")
    return report


def _figure_lines(figures):
    lines = ["", "## Figures", ""]
    for f in figures:
        lines += [f"![{f.stem}](figures/{f.name})", ""]
    return lines


def _report(results, theory, compliance, figures, walls, total, jobs, out_dir):
    case = result_case(results[0])
    sp = case.specimen
    lines = [
        "# demfat: reproduction of Sec. 4.1 (double-edge-cracked plate)", "",
        f"demfat {__version__}. Total wall time {total:.1f} s with {jobs} job(s).", "",
        "## Case", "",
        f"- plate 2b = {1e3 * sp.width:g} mm, h = {1e3 * sp.height:g} mm, w = {sp.thickness:g} m, "
        f"a0 = {1e3 * sp.crack_length:g} mm (double edge crack)",
        f"- E = {case.material.E / 1e9:g} GPa, k_n0 = k_s0 = {case.kn:.4g} N/m, "
        f"sigma = {case.loading.sigma / 1e6:g} MPa",
        f"- Paris law (Eq. 16): C = {case.paris.C:g}, M = {case.paris.M:g}, K_ref = "
        f"{case.paris.K_ref:g} Pa m^0.5",
        f"- Sec. 3.2 scheme '{case.fatigue.scheme}', D1 = {case.fatigue.D1:g}, step cap dD_max = "
        f"{case.fatigue.dD_max:g}, stop at a/b = {case.fatigue.a_rel_max:g}",
        "- case files: " + ", ".join(f"`cases/{r.name}.toml`" for r in results), "",
        "## Runs", "",
        "| case | d (mm) | particles | steps | final N | final a/b | status | wall (s) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r, wall in zip(results, walls):
        la = r.lattice_attrs
        lines.append(f"| {r.name} | {1e3 * la['diameter']:g} | {la['n_particles']} | "
                     f"{r.steps} | {r.attrs['final_N']:.6g} | "
                     f"{r.attrs['final_a_rel']:.4f} | {r.attrs['status']} | {wall:.2f} |")
    lines += ["", "## Error against the theory (Eq. 15-20)", "",
              "dN/N = N_DEM / N_theory - 1 at the same a/b; the ratio is delta0/delta.", "",
              "| case | a/b | N DEM | N theory | dN/N | ratio DEM | ratio theory | d ratio |",
              "|---|---|---|---|---|---|---|---|"]
    for comp in theory:
        for row in comp.rows:
            lines.append(f"| {comp.name} | {row.a_rel:.2f} | {row.n_dem:.6g} | "
                         f"{row.n_ref:.6g} | {100 * row.dn_rel:+.2f}% | {row.ratio_dem:.4f} | "
                         f"{row.ratio_ref:.4f} | {row.dratio:+.4f} |")
    lines += ["", "## Where the gap comes from", "",
              "The compliance prediction breaks the recorded crack path contact by contact (exact "
              "solves) and integrates the Paris law over the lattice's own G(a). "
              "DEM - compliance is the error of the Sec. 3.2 integration; compliance - theory "
              "the error of the discretisation.", "",
              "| case | a/b | DEM - theory | DEM - compliance | compliance - theory | "
              "G loop / G compliance |", "|---|---|---|---|---|---|"]
    for comp_t, (cc, dem, disc) in zip(theory, compliance):
        g_ratio = cc.g_loop / cc.g
        for row_t in comp_t.rows:
            row_d = next((r for r in dem.rows if r.a_rel == row_t.a_rel), None)
            row_c = next((r for r in disc.rows if r.a_rel == row_t.a_rel), None)
            if row_d is None or row_c is None:
                continue
            lines.append(f"| {comp_t.name} | {row_t.a_rel:.2f} | {100 * row_t.dn_rel:+.2f}% | "
                         f"{100 * row_d.dn_rel:+.2f}% | {100 * row_c.dn_rel:+.2f}% | "
                         f"{g_ratio.min():.4f} - {g_ratio.max():.4f} |")
    lines += _figure_lines(figures)
    lines += ["## Comparison tables", "", "```"]
    lines += [comparison_table(c) for c in theory]
    lines += ["```", ""]
    return "\n".join(lines)


def reproduce_beam(out_dir, jobs=1, log=print) -> Path:
    """Run, compare and plot the beam of Sec. 4.2; returns the path of REPORT.md."""
    out_dir = Path(out_dir)
    writable_folder(out_dir / "cases", "reproduction")
    start = time.perf_counter()
    case_file = out_dir / "cases" / "beam_bazant_xu.toml"
    write_text(case_file, beam_case_text())
    out = out_dir / "beam_bazant_xu.h5"
    log("running the beam ...")
    wall = _run(case_file, out)
    result = open_result(out)
    theory = compare_theory(result)
    cc, dem, disc = compare_compliance(result)
    result = open_result(out)
    figures = make_figures([result], out_dir=out_dir / "figures")
    total = time.perf_counter() - start
    report = out_dir / "REPORT.md"
    write_text(report, _beam_report(result, theory, cc, dem, disc, figures, wall, total))
    log(f"wrote {report} ({total:.1f} s)")
    return report


def reproduce_all(out_dir, jobs=2, log=print) -> Path:
    """The plates into out_dir/plate, the beam into out_dir/beam, and an index REPORT.md."""
    out_dir = writable_folder(out_dir, "reproduction")
    plate = reproduce_plate(out_dir / "plate", jobs, log)
    beam = reproduce_beam(out_dir / "beam", jobs, log)
    report = out_dir / "REPORT.md"
    write_text(report, "\n".join([
        "# demfat: reproduction of the paper", "",
        f"demfat {__version__}.", "",
        f"- Sec. 4.1, double-edge-cracked plate: [plate/REPORT.md]({plate.relative_to(out_dir)})",
        f"- Sec. 4.2, three-point-bend beam: [beam/REPORT.md]({beam.relative_to(out_dir)})", ""]))
    return report


def _beam_report(result, theory, cc, dem, disc, figures, wall, total):
    case = result_case(result)
    sp, la, at = case.specimen, result.lattice_attrs, result.attrs
    m = case.paris.M
    dims = ", ".join(f"{k.removeprefix('effective_')} = {1e3 * v:.4g} mm" for k, v in la.items()
                     if k.startswith("effective_"))
    tip = {k.removeprefix("initial_tip_"): v for k, v in at.items()
           if k.startswith("initial_tip_")}
    lines = [
        "# demfat: reproduction of Sec. 4.2 (three-point-bend beam)", "",
        f"demfat {__version__}. Total wall time {total:.1f} s.", "",
        "## Case", "",
        f"- beam H = {1e3 * sp.depth:g} mm, S = {1e3 * sp.span:g} mm, L = {1e3 * sp.length:g} mm, "
        f"w = {1e3 * sp.thickness:g} mm, a0 = {1e3 * sp.crack_length:g} mm at N = "
        f"{case.fatigue.N0:g}, platen {1e3 * case.platen_width:g} mm",
        f"- effective (whole particles of d = {1e3 * case.packing.diameter:g} mm): {dims}",
        f"- E = {case.material.E / 1e6:g} MPa, k_n0 = k_s0 = {case.kn:.4g} N/m, F = "
        f"{case.loading.force:g} N",
        f"- Paris law (Eq. 16): C = {case.paris.C:g} m/cycle, M = {m:g}, K_ref = "
        f"{case.paris.K_ref:g} Pa m^0.5. The paper omits C: this C is a placeholder, not a fit "
        "(`demfat calibrate` sets it from measured points)",
        f"- initial tip: a_c0 = {1e3 * tip.get('a_c0', 0):.4g} mm, p = {tip.get('p', 0):.4g} "
        f"({tip.get('p_source', '')}) -> D = {tip.get('D', 0):.4f}; the model's own p = "
        f"{tip.get('p_model', 0):.4g} (a_c = {1e3 * tip.get('a_c', 0):.4g} mm by Eq. 12)",
        f"- Sec. 3.2 scheme '{case.fatigue.scheme}', step control '{case.fatigue.step_control}'",
        "",
        "## Run", "",
        "| case | particles | steps | final N | final a/H | status | wall (s) |",
        "|---|---|---|---|---|---|---|",
        f"| {result.name} | {la['n_particles']} | {result.steps} | {at['final_N']:.6g} | "
        f"{at['final_a_rel']:.4f} | {at['status']} | {wall:.2f} |", "",
        "## Energy release rate: lattice against the formula", "",
        "G of the lattice from the compliance jump of each broken contact, against K^2/E of "
        "Guinea et al. (1998) at the contact's middle a + d/2.", "",
        "| a/H | G lattice (J/m^2) | G formula (J/m^2) | ratio |", "|---|---|---|---|"]
    for x, g, gf, r in g_table(cc):
        lines.append(f"| {x:.3f} | {g:.5g} | {gf:.5g} | {r:.4f} |")
    lines += ["", "## N: DEM, compliance and theory", "",
              "With M = %g the rate goes as G^%.3g: the compliance-theory gap of N follows "
              "from the G ratio, (G_lattice/G_formula)^(-M/2), weighted by where the cycles "
              "are spent (predicted column: the Paris integral of the formula with its rate "
              "scaled by the G ratio, i.e. the compliance N)." % (m, m / 2), "",
              "| a/H | N DEM | N compliance | DEM - compliance | N theory | compliance - "
              "theory | (G ratio at a0)^(-M/2) - 1 |", "|---|---|---|---|---|---|---|"]
    first = float(cc.g[0] / cc.g_formula[0]) ** (-m / 2) - 1
    for row_d, row_c in zip(dem.rows, disc.rows):
        lines.append(f"| {row_d.a_rel:.2f} | {row_d.n_dem:.6g} | {row_d.n_ref:.6g} | "
                     f"{100 * row_d.dn_rel:+.2f}% | {row_c.n_ref:.6g} | "
                     f"{100 * row_c.dn_rel:+.2f}% | {100 * first:+.2f}% |")
    lines += _figure_lines(figures)
    lines += ["## Comparison tables", "", "```", comparison_table(theory),
              comparison_table(dem), g_table_text(cc), "```", ""]
    return "\n".join(lines)
