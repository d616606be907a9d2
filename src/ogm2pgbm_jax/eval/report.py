"""Tables (Markdown, CSV, LaTeX) and figures of a ``reproduce`` run.

Every table comes twice, under the robust rule (the default, :func:`~.metrics.convergence`:
a run that is lost for more than 5 % of its scans after first reaching 0.5 m, or that ends
lost, has failed) and under the paper's rule (:func:`~.metrics.paper_convergence`: within
0.5 m once in the first 95 % of the sequence), so a lost run is never hidden in a mean:

* Table 1, pose tracking (AMCL, GMCL, GBL): translational RMSE (cm) / rotational RMSE (deg)
  of the absolute pose error, median over the successful runs, the success rate next to it
  and, where runs failed, the median over all runs.  Paper's rule: mean +- std over the
  converged seeds and the failed ones.
* Table 2, global localization (AMCL, GMCL, GMCL+GBL): median convergence time over all
  runs (a failed run never converges; "-" when half or more fail), success rate, RMSE of
  the successful runs and of all runs.  Paper's rule: the same with its convergence.
* Figures: box plot of the translational errors per method and sequence, bar chart of the
  convergence times, trajectory plots over the map.
"""

from __future__ import annotations

import csv
import io
from pathlib import Path
from typing import Any

import numpy as np

from .._fileio import atomic_write, write_text_atomic

LABELS = {"amcl": "AMCL", "gmcl": "GMCL", "gbl": "GBL", "gmcl+gbl": "GMCL+GBL"}
COLORS = {"amcl": "C0", "gmcl": "C1", "gbl": "C2", "gmcl+gbl": "C3"}
TABLE1 = (("amcl", "tracking"), ("gmcl", "tracking"), ("gbl", "tracking"))
GLOBAL = (("amcl", "global"), ("gmcl", "global"), ("gmcl+gbl", "global"))
#: The methods whose trajectories are drawn (pose tracking, and GMCL+GBL once converged).
TRAJECTORIES = TABLE1 + (("gmcl+gbl", "global"),)


def _row_label(method: str, mode: str) -> str:
    return LABELS[method] + (" (global)" if mode == "global" else "")


def _index(cells: list[dict[str, Any]]) -> dict[tuple[str, str, str], dict[str, Any]]:
    return {(c["method"], c["mode"], c["sequence"]): c for c in cells}


def _pm(mean, std, scale=1.0, digits=2) -> str:
    if mean is None:
        return "-"
    return f"{mean * scale:.{digits}f} ± {(std or 0.0) * scale:.{digits}f}"


def _med(st: dict[str, Any], scale: float = 1.0, digits: int = 2) -> str:
    return "-" if st is None or st["median"] is None else f"{st['median'] * scale:.{digits}f}"


def _success(sm: dict[str, Any], n: int) -> str:
    return f"{n - sm['num_failed']}/{n} ok"


def throughput(cells: list[dict[str, Any]]) -> dict[str, Any]:
    """Simulated sensor seconds localized per wall second, summed over seeds, per method
    (cells computed in this run only; None when everything came from the cache)."""
    out: dict[str, Any] = {}
    for m in LABELS:
        for mode in ("tracking", "global", None):
            sel = [c for c in cells if c["method"] == m and (mode is None or c["mode"] == mode)
                   and c["computed_seeds"] and c["wall_s"] > 0]
            if not sel:
                continue
            sensor = sum(c["sensor_s"] * len(c["computed_seeds"]) for c in sel)
            wall = sum(c["wall_s"] for c in sel)
            out[m if mode is None else f"{m}/{mode}"] = {
                "sensor_s": sensor, "wall_s": wall, "sensor_s_per_wall_s": sensor / wall}
    return out


def _table1_text(sm: dict[str, Any], n: int) -> str:
    """Robust rule: median RMSE of the successful runs, success rate, median of all runs."""
    ok = n - sm["num_failed"]
    head = "failed" if ok == 0 else f"{_med(sm['trans_rmse_m'], 100)} / {_med(sm['rot_rmse_deg'])}"
    tail = f" (all {_med(sm['trans_rmse_m_all'], 100)} cm)" if ok < n else ""
    return f"{head} [{_success(sm, n)}]{tail}"


def _table1_paper_text(sm: dict[str, Any], n: int) -> str:
    p = sm["paper"]
    f = p["num_failed"]
    if f == n:
        return f"failed ({f}/{n})"
    t, r = p["trans_rmse_m"], p["rot_rmse_deg"]
    return f"{_pm(t['mean'], t['std'], 100)} / {_pm(r['mean'], r['std'])}" \
        + (f" ({f}/{n} failed)" if f else "")


def _convergence_text(sm: dict[str, Any], n: int) -> str:
    med = sm["convergence_time_s_median_all"]
    ok = n - sm["num_failed"]
    rm = f"{_med(sm['trans_rmse_m'], 100)} cm" if ok else "-"
    tail = f", all {_med(sm['trans_rmse_m_all'], 100)} cm" if ok < n else ""
    return ("-" if med is None else f"{med:.1f} s") + f" [{_success(sm, n)}], RMSE {rm}{tail}"


def _convergence_paper_text(sm: dict[str, Any], n: int) -> str:
    p = sm["paper"]
    med, ct, f = p["convergence_time_s_median_all"], p["convergence_time_s"], p["num_failed"]
    t = p["trans_rmse_m"]
    return ("-" if med is None else f"{med:.1f} s") \
        + (f" ({_pm(ct['mean'], ct['std'], 1, 1)})" if ct["mean"] is not None else "") \
        + f", {f}/{n} failed" + (f", RMSE {_pm(t['mean'], t['std'], 100)} cm"
                                 if t["mean"] is not None else "")


#: (title, jobs, cell text) of the four tables, in the order they are printed.
TABLES = (
    ("Table 1. Pose tracking: translational RMSE [cm] / rotational RMSE [deg] of the absolute "
     "pose error, median over the successful runs [successful/all] (median over all runs where "
     "some failed). A run succeeds when, after first coming within 0.5 m, it is farther than "
     "0.5 m for at most 5 % of its scans and ends within 0.5 m; its RMSE is taken from the "
     "first stamp from which the error stays within 0.5 m (excursions under 2 s allowed).",
     TABLE1, _table1_text),
    ("Table 1 (the paper's rule). The same runs, mean ± std over the seeds that came within "
     "0.5 m once in the first 95 % of the sequence, RMSE from then on; failures = the others.",
     TABLE1, _table1_paper_text),
    ("Table 2. Global localization: median convergence time over all runs (a failed run never "
     "converges; '-' when half or more fail) [successful/all], translational RMSE of the "
     "successful runs (and of all runs where some failed); rules as in Table 1, each run judged "
     "from the scan on where it first claims the pose (x, y, yaw variances all below 0.05).",
     GLOBAL, _convergence_text),
    ("Table 2 (the paper's rule). Median convergence time over all seeds (mean ± std over the "
     "converged seeds), failures, translational RMSE mean ± std over the converged seeds.",
     GLOBAL, _convergence_paper_text),
)


def table_rows(results: dict[str, Any]) -> tuple[list[str], list[tuple[str, list[list[str]]]]]:
    """``(sequences, [(title, rows), ...])`` of :data:`TABLES` as text cells (tables without
    a row are left out)."""
    idx = _index(results["cells"])
    seqs = list(results["sequences"])
    out = []
    for title, jobs, text in TABLES:
        rows = []
        for m, mode in jobs:
            if not any((m, mode, s) in idx for s in seqs):
                continue
            row = [_row_label(m, mode) if mode == "tracking" or m == "gmcl+gbl" else LABELS[m]]
            for s in seqs:
                c = idx.get((m, mode, s))
                row.append("skipped" if c is None else text(c["metrics"]["summary"],
                                                            c["num_seeds"]))
            rows.append(row)
        if rows:
            out.append((title, rows))
    return seqs, out


def _md(header: list[str], rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines) + "\n"


def _revision(prov: dict[str, Any]) -> str:
    """``git 0123456789`` or, for an install without a recorded revision, the source digest."""
    if prov.get("git_revision"):
        return f"git {prov['git_revision'][:10]}"
    return f"sources {prov.get('source_sha256') or 'unknown'}"


def markdown(results: dict[str, Any]) -> str:
    seqs, tables = table_rows(results)
    cfg = results["config"]
    prov = results["provenance"]
    out = (f"Building: {results['building']['name']}. Seeds: {cfg['seeds']} per particle filter "
           f"(GBL: {cfg['gbl_starts']} perturbed starts), sequences of {cfg['duration']:g} s. "
           f"ogm2pgbm_jax {prov['version']} ({_revision(prov)}), "
           f"JAX {prov['jax']} on {prov['num_devices']} x {prov['device_kind']}.\n")
    for title, rows in tables:
        out += f"\n**{title}**\n\n" + _md(["method"] + seqs, rows)
    if results.get("skipped"):
        out += "\n" + "".join(f"- {LABELS[m]} skipped: {why}\n"
                              for m, why in results["skipped"].items())
    return out


def csv_text(results: dict[str, Any]) -> str:
    """One row per cell, rule and quantity (``rule`` robust or paper; ``runs`` the runs the
    statistics are over: successful, all or converged)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["table", "rule", "method", "mode", "sequence", "quantity", "unit", "runs",
                "mean", "std", "median", "min", "max", "count", "failed", "seeds"])

    def num(v, scale=1.0):
        return "" if v is None else f"{v * scale:.6g}"

    for c in results["cells"]:
        sm = c["metrics"]["summary"]
        p = sm["paper"]
        table = "table1" if (c["method"], c["mode"]) in TABLE1 else "table2"
        rows = [("robust", "trans_rmse", "cm", "successful", sm["trans_rmse_m"], 100.0),
                ("robust", "trans_rmse", "cm", "all", sm["trans_rmse_m_all"], 100.0),
                ("robust", "rot_rmse", "deg", "successful", sm["rot_rmse_deg"], 1.0),
                ("robust", "rot_rmse", "deg", "all", sm["rot_rmse_deg_all"], 1.0),
                ("paper", "trans_rmse", "cm", "converged", p["trans_rmse_m"], 100.0),
                ("paper", "rot_rmse", "deg", "converged", p["rot_rmse_deg"], 1.0)]
        if c["mode"] == "global":
            rows += [("robust", "convergence_time", "s", "successful", sm["convergence_time_s"],
                      1.0),
                     ("paper", "convergence_time", "s", "converged", p["convergence_time_s"], 1.0)]
        for rule, q, unit, runs, st, scale in rows:
            w.writerow([table, rule, c["method"], c["mode"], c["sequence"], q, unit, runs,
                        num(st["mean"], scale), num(st["std"], scale), num(st["median"], scale),
                        num(st["min"], scale), num(st["max"], scale), st["count"],
                        sm["num_failed"] if rule == "robust" else p["num_failed"],
                        c["num_seeds"]])
    return buf.getvalue()


def latex(results: dict[str, Any]) -> str:
    seqs, tables = table_rows(results)

    def tex(s: str) -> str:
        return s.replace("±", r"$\pm$").replace("%", r"\%").replace("_", r"\_")

    def tab(caption: str, rows: list[list[str]]) -> str:
        lines = [r"\begin{table}[t]", r"\centering", r"\small",
                 r"\caption{" + tex(caption) + "}", r"\begin{tabular}{l" + "c" * len(seqs) + "}",
                 r"\hline", "method & " + " & ".join(seqs) + r" \\", r"\hline"]
        lines += [" & ".join(tex(x) for x in r) + r" \\" for r in rows]
        lines += [r"\hline", r"\end{tabular}", r"\end{table}"]
        return "\n".join(lines) + "\n"

    return "\n".join(tab(title, rows) for title, rows in tables)


# --------------------------------------------------------------------------------------
# figures
# --------------------------------------------------------------------------------------
def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: Path) -> None:
    with atomic_write(path) as f:
        fig.savefig(f, format="png", dpi=110, bbox_inches="tight")


def boxplot(cells: list[dict[str, Any]], seqs: list[str], path: Path) -> None:
    """Translational APE per pose (converged part, all seeds pooled), cm, per method x sequence."""
    plt = _plt()
    idx = _index(cells)
    rows = [(m, mode) for m, mode in TRAJECTORIES if any((m, mode, s) in idx for s in seqs)]
    fig, ax = plt.subplots(figsize=(max(7, 1.6 * len(seqs) * max(len(rows), 1) / 2.5), 4.5))
    width = 0.8 / max(len(rows), 1)
    for k, (m, mode) in enumerate(rows):
        data, pos = [], []
        for j, s in enumerate(seqs):
            c = idx.get((m, mode, s))
            if c is None:
                continue
            tr, ci = c["_trans"], c["_conv"]
            parts = [tr[i, ci[i]:] for i in range(tr.shape[0]) if ci[i] >= 0]
            v = np.concatenate(parts) * 100 if parts else np.array([np.nan])
            data.append(v[np.isfinite(v)] if np.isfinite(v).any() else [np.nan])
            pos.append(j + (k - (len(rows) - 1) / 2) * width)
        if not data:
            continue
        bp = ax.boxplot(data, positions=pos, widths=width * 0.9, showfliers=False,
                        patch_artist=True, manage_ticks=False,
                        medianprops={"color": "k", "lw": 1.2})
        for b in bp["boxes"]:
            b.set_facecolor(COLORS[m])
            b.set_alpha(0.6)
        ax.plot([], [], "s", color=COLORS[m], alpha=0.6, label=_row_label(m, mode))
    ax.set_xticks(range(len(seqs)))
    ax.set_xticklabels(seqs)
    ax.set_xlabel("sequence (world - humans)")
    ax.set_ylabel("translational error [cm]")
    ax.set_yscale("log")
    ax.set_title("Absolute translational error per pose (converged part, all seeds)")
    ax.grid(True, axis="y", alpha=0.3, which="both")
    ax.legend(loc="upper left", fontsize=8)
    _save(fig, path)
    plt.close(fig)


#: White box behind the "k/n" failure labels, so they read over bars and grid lines.
_LABEL_BOX = {"boxstyle": "round,pad=0.15", "facecolor": "white", "edgecolor": "none",
              "alpha": 0.85}


def convergence_chart(cells: list[dict[str, Any]], seqs: list[str], path: Path) -> None:
    """Median convergence time over all seeds (bars; whiskers: quartiles, a failed seed counted
    at the slowest converged one), failures."""
    plt = _plt()
    idx = _index(cells)
    rows = [(m, mode) for m, mode in GLOBAL if any((m, mode, s) in idx for s in seqs)]
    fig, ax = plt.subplots(figsize=(max(7, 1.4 * len(seqs)), 4.5))
    width = 0.8 / max(len(rows), 1)
    top = 1.0
    for k, (m, mode) in enumerate(rows):
        for j, s in enumerate(seqs):
            c = idx.get((m, mode, s))
            if c is None:
                continue
            # As in Table 2: the median over all seeds, a failed seed never converging.
            t = np.array([np.inf if r["failed"] or r["convergence_time_s"] is None
                          else r["convergence_time_s"] for r in c["metrics"]["seeds"]], float)
            n, f = c["num_seeds"], c["metrics"]["summary"]["num_failed"]
            x = j + (k - (len(rows) - 1) / 2) * width
            med = float(np.median(t)) if t.size else np.inf
            if np.isfinite(med):
                # Quartiles with the failed seeds at the slowest converged one (the whisker
                # stops there; inf would also make numpy's interpolation warn).
                finite_max = float(t[np.isfinite(t)].max())
                lo, hi = np.percentile(np.minimum(t, finite_max), [25, 75])
                ax.bar(x, med, width * 0.9, color=COLORS[m], alpha=0.8,
                       label=LABELS[m] if j == 0 or not ax.get_legend_handles_labels()[1].count(
                           LABELS[m]) else None)
                ax.errorbar(x, med, yerr=[[med - lo], [hi - med]], color="k", capsize=2, lw=0.8)
                top = max(top, hi)
                if f:
                    ax.text(x, hi, f"{f}/{n}", ha="center", va="bottom", fontsize=8.5,
                            fontweight="bold", color=COLORS[m], bbox=_LABEL_BOX)
            else:
                ax.text(x, 0, f"{f}/{n}", ha="center", va="bottom", fontsize=8.5,
                        fontweight="bold", color=COLORS[m], bbox=_LABEL_BOX)
    handles, labels = ax.get_legend_handles_labels()
    seen = {}
    for h, lab in zip(handles, labels):
        seen.setdefault(lab, h)
    for m, _ in rows:
        if LABELS[m] not in seen:
            seen[LABELS[m]] = plt.Rectangle((0, 0), 1, 1, color=COLORS[m], alpha=0.8)
    seen["k/n above a bar: k of the n runs failed"] = plt.Line2D([], [], ls="")
    ax.legend(seen.values(), seen.keys(), loc="upper left", bbox_to_anchor=(1.01, 1.0),
              fontsize=8, frameon=False)
    ax.set_xticks(range(len(seqs)))
    ax.set_xticklabels(seqs)
    ax.set_xlabel("sequence (world - humans)")
    ax.set_ylabel("convergence time [s]")
    ax.set_ylim(0, top * 1.3)
    ax.set_xlim(-0.5, len(seqs) - 0.5)
    ax.set_title("Global localization: median time to within 0.5 m over all seeds, a failed "
                 "seed never converging (whiskers: quartiles)", fontsize=9)
    ax.grid(True, axis="y", alpha=0.3)
    _save(fig, path)
    plt.close(fig)


def trajectories(cells: list[dict[str, Any]], seqs: dict[str, Any], grid: Any,
                 path: Path) -> list[str]:
    """Ground truth (on top) and seed 0 of every method over the map, per sequence, with one
    legend for all panels; returns the legend's labels."""
    from ..localize.sequence import sequence_arrays
    from ..maps.grid import grid_to_world

    plt = _plt()
    idx = _index(cells)
    names = list(seqs)
    ncol = min(3, len(names))
    nrow = -(-len(names) // ncol)
    aspect = grid.height / max(grid.width, 1)
    fig, axes = plt.subplots(nrow, ncol, figsize=(5.2 * ncol, 5.2 * nrow * aspect + 1.6),
                             squeeze=False, constrained_layout=True)
    img = np.full(grid.shape, 0.75)
    img[grid.free] = 1.0
    img[grid.occupied] = 0.0
    c0 = grid_to_world(np.array([[0.0, 0.0], [grid.width, grid.height]]),
                       np.asarray(grid.origin), grid.resolution)
    extent = (c0[0, 0], c0[1, 0], c0[0, 1], c0[1, 1])
    for ax in axes.flat[len(names):]:
        ax.axis("off")
    for ax, s in zip(axes.flat, names):
        ax.imshow(img, cmap="gray", origin="lower", vmin=0, vmax=1, extent=extent)
        gt = sequence_arrays(seqs[s]).ground_truth
        # The ground truth on top of the estimates (a thin dashed line shows what it covers).
        ax.plot(gt[:, 0], gt[:, 1], "--", color="k", lw=1.0, zorder=10, label="ground truth")
        for m, mode in TRAJECTORIES:
            c = idx.get((m, mode, s))
            if c is None:
                continue
            p = c["_poses"][0]
            label = f"{_row_label(m, mode)} (seed 0)"
            if mode == "global":  # from its convergence on (before, it is searching)
                k = int(c["_conv"][0])
                if k < 0:
                    continue
                p = p[k:]
                label = f"{_row_label(m, mode)} (seed 0, once converged)"
            ax.plot(p[:, 0], p[:, 1], "-", color=COLORS[m], lw=1.8, alpha=0.8, zorder=5,
                    label=label)
        ax.set_xlim(extent[0], extent[1])
        ax.set_ylim(extent[2], extent[3])
        ax.set_title(f"sequence {s}")
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.set_aspect("equal")
    # One legend for all panels: every method that appears in any of them.
    legend: dict[str, Any] = {}
    for ax in axes.flat:
        for h, lab in zip(*ax.get_legend_handles_labels()):
            legend.setdefault(lab, h)
    fig.legend(list(legend.values()), list(legend), loc="outside lower center",
               ncol=min(len(legend), 4), fontsize=9)
    fig.suptitle("Trajectories in the BIM map (seed 0 of each method)")
    _save(fig, path)
    plt.close(fig)
    return list(legend)


def write_all(out: Path, results: dict[str, Any], cells: list[dict[str, Any]], grid: Any,
              seqs: dict[str, Any], figures: bool = True) -> list[str]:
    """Write the tables and figures into ``out``; returns the file names."""
    out = Path(out)
    write_text_atomic(out / "table.md", markdown(results))
    write_text_atomic(out / "table.csv", csv_text(results))
    write_text_atomic(out / "table.tex", latex(results))
    files = ["table.md", "table.csv", "table.tex", "results.json"]
    if figures and cells:
        names = list(seqs)
        boxplot(cells, names, out / "boxplot_trans.png")
        files.append("boxplot_trans.png")
        if any(c["mode"] == "global" for c in cells):
            convergence_chart(cells, names, out / "convergence.png")
            files.append("convergence.png")
        trajectories(cells, seqs, grid, out / "trajectories.png")
        files.append("trajectories.png")
    return files
