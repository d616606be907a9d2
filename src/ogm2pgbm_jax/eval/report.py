"""Tables (Markdown, CSV, LaTeX) and figures of a ``reproduce`` run.

* Table 1 (the paper's layout): translational RMSE (cm) / rotational RMSE (deg) of the
  absolute pose error per method and sequence, mean +- std over the seeds that converged,
  and the number of failed seeds (not within 0.5 m in the first 95 % of the sequence);
  pose tracking for AMCL, GMCL and GBL, and GMCL+GBL after its global localization.
* Convergence table: global localization (AMCL, GMCL, GMCL+GBL), median convergence time
  over all seeds (failed seeds count as never: "-" when half or more fail), mean +- std over
  the converged seeds, failures.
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
TABLE1 = (("amcl", "tracking"), ("gmcl", "tracking"), ("gbl", "tracking"),
          ("gmcl+gbl", "global"))
GLOBAL = (("amcl", "global"), ("gmcl", "global"), ("gmcl+gbl", "global"))


def _row_label(method: str, mode: str) -> str:
    return LABELS[method] + (" (global)" if method == "gmcl+gbl" else "")


def _index(cells: list[dict[str, Any]]) -> dict[tuple[str, str, str], dict[str, Any]]:
    return {(c["method"], c["mode"], c["sequence"]): c for c in cells}


def _pm(mean, std, scale=1.0, digits=2) -> str:
    if mean is None:
        return "-"
    return f"{mean * scale:.{digits}f} ± {(std or 0.0) * scale:.{digits}f}"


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


def _table1_text(sm: dict[str, Any], n: int, f: int) -> str:
    if f == n:
        return f"failed ({f}/{n})"
    t, r = sm["trans_rmse_m"], sm["rot_rmse_deg"]
    return f"{_pm(t['mean'], t['std'], 100)} / {_pm(r['mean'], r['std'])}" \
        + (f" ({f}/{n} failed)" if f else "")


def _convergence_text(sm: dict[str, Any], n: int, f: int) -> str:
    med = sm["convergence_time_s_median_all"]
    ct = sm["convergence_time_s"]
    return ("-" if med is None else f"{med:.1f} s") \
        + (f" ({_pm(ct['mean'], ct['std'], 1, 1)})" if ct["mean"] is not None else "") \
        + f", {f}/{n} failed"


def table_rows(results: dict[str, Any]) -> tuple[list[str], list[list[str]], list[list[str]]]:
    """``(sequences, table1_rows, convergence_rows)`` as text cells."""
    idx = _index(results["cells"])
    seqs = list(results["sequences"])

    def rows(jobs, label, text):
        out = []
        for m, mode in jobs:
            if not any((m, mode, s) in idx for s in seqs):
                continue
            row = [label(m, mode)]
            for s in seqs:
                c = idx.get((m, mode, s))
                row.append("skipped" if c is None else text(
                    c["metrics"]["summary"], c["num_seeds"], c["metrics"]["summary"]["num_failed"]))
            out.append(row)
        return out

    return (seqs, rows(TABLE1, _row_label, _table1_text),
            rows(GLOBAL, lambda m, mode: LABELS[m], _convergence_text))


def _md(header: list[str], rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines) + "\n"


def markdown(results: dict[str, Any]) -> str:
    seqs, t1, conv = table_rows(results)
    cfg = results["config"]
    prov = results["provenance"]
    head = (f"Building: {results['building']['name']}. Seeds: {cfg['seeds']} per particle filter "
            f"(GBL: {cfg['gbl_starts']} perturbed starts), sequences of {cfg['duration']:g} s. "
            f"ogm2pgbm_jax {prov['version']} (git {str(prov['git_revision'])[:10]}), "
            f"JAX {prov['jax']} on {prov['num_devices']} x {prov['device_kind']}.\n\n")
    out = head + ("**Table 1. Pose tracking: translational RMSE [cm] / rotational RMSE [deg] of "
                  "the absolute pose error, mean ± std over the converged seeds; failures = "
                  "seeds not within 0.5 m in the first 95 % of the sequence.**\n\n")
    out += _md(["method"] + seqs, t1)
    if conv:
        out += ("\n**Table 2. Global localization: median convergence time over all seeds "
                "(failed = never; '-' when half or more fail), (mean ± std over the converged "
                "seeds), failures.**\n\n")
        out += _md(["method"] + seqs, conv)
    if results.get("skipped"):
        out += "\n" + "".join(f"- {LABELS[m]} skipped: {why}\n"
                              for m, why in results["skipped"].items())
    return out


def csv_text(results: dict[str, Any]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["table", "method", "mode", "sequence", "quantity", "unit", "mean", "std",
                "median", "min", "max", "count", "failed", "seeds"])

    def num(v, scale=1.0):
        return "" if v is None else f"{v * scale:.6g}"

    for c in results["cells"]:
        sm = c["metrics"]["summary"]
        table = "table1" if (c["method"], c["mode"]) in TABLE1 else "other"
        rows = [(table, "trans_rmse", "cm", sm["trans_rmse_m"], 100.0),
                (table, "rot_rmse", "deg", sm["rot_rmse_deg"], 1.0)]
        if c["mode"] == "global":
            rows.append(("convergence", "convergence_time", "s", sm["convergence_time_s"], 1.0))
        for tab, q, unit, st, scale in rows:
            w.writerow([tab, c["method"], c["mode"], c["sequence"], q, unit,
                        num(st["mean"], scale), num(st["std"], scale), num(st["median"], scale),
                        num(st["min"], scale), num(st["max"], scale), st["count"],
                        sm["num_failed"], c["num_seeds"]])
    return buf.getvalue()


def latex(results: dict[str, Any]) -> str:
    seqs, t1, conv = table_rows(results)

    def tex(s: str) -> str:
        return s.replace("±", r"$\pm$").replace("%", r"\%").replace("_", r"\_")

    def tab(caption: str, rows: list[list[str]]) -> str:
        lines = [r"\begin{table}[t]", r"\centering", r"\small",
                 r"\caption{" + caption + "}", r"\begin{tabular}{l" + "c" * len(seqs) + "}",
                 r"\hline", "method & " + " & ".join(seqs) + r" \\", r"\hline"]
        lines += [" & ".join(tex(x) for x in r) + r" \\" for r in rows]
        lines += [r"\hline", r"\end{tabular}", r"\end{table}"]
        return "\n".join(lines) + "\n"

    out = tab("Pose tracking: translational RMSE [cm] / rotational RMSE [deg], mean $\\pm$ std "
              "over converged seeds, failures.", t1)
    if conv:
        out += "\n" + tab("Global localization: median convergence time [s] (mean $\\pm$ std "
                          "over converged seeds), failures.", conv)
    return out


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
    rows = [(m, mode) for m, mode in TABLE1 if any((m, mode, s) in idx for s in seqs)]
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
                    ax.text(x, hi, f"{f}/{n}\nfailed", ha="center", va="bottom", fontsize=6)
            else:
                ax.text(x, 0, f"{f}/{n}\nfailed", ha="center", va="bottom", fontsize=6,
                        color=COLORS[m])
    handles, labels = ax.get_legend_handles_labels()
    seen = {}
    for h, lab in zip(handles, labels):
        seen.setdefault(lab, h)
    for m, _ in rows:
        if LABELS[m] not in seen:
            seen[LABELS[m]] = plt.Rectangle((0, 0), 1, 1, color=COLORS[m], alpha=0.8)
    ax.legend(seen.values(), seen.keys(), loc="upper left", fontsize=8)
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
                 path: Path) -> None:
    """Ground truth and seed 0 of every pose-tracking method over the map, per sequence."""
    from ..filters.runner import sequence_arrays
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
        ax.plot(gt[:, 0], gt[:, 1], "k-", lw=1.6, label="ground truth")
        for m, mode in TABLE1:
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
            ax.plot(p[:, 0], p[:, 1], "-", color=COLORS[m], lw=0.9, alpha=0.85, label=label)
        ax.set_xlim(extent[0], extent[1])
        ax.set_ylim(extent[2], extent[3])
        ax.set_title(f"sequence {s}")
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.set_aspect("equal")
    handles, labels = axes.flat[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncol=min(len(labels), 5),
               fontsize=8)
    fig.suptitle("Trajectories in the BIM map (seed 0 of each method)")
    _save(fig, path)
    plt.close(fig)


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
