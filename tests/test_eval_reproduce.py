"""``ogm2pgbm-jax reproduce`` on a tiny setting (one module-scoped run): files, numbers against
an independent recomputation from the cached trajectories, provenance, resume from the
cache, a corrupt cache entry, and the bad inputs of the issue."""

import json
import math
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from ogm2pgbm_jax.cli import main
from ogm2pgbm_jax.eval.runner import CellCache, ReproduceConfig, check_output_dir, git_revision
from ogm2pgbm_jax.errors import ParameterError

TINY = ["--sequences", "1-1", "--methods", "amcl", "--seeds", "3", "--duration", "4",
        "--no-progress"]


def _run(out, *extra, capsys=None):
    code = main(["reproduce", "-o", str(out), *TINY, *extra])
    return code


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("reproduce") / "results"
    assert _run(out) == 0
    return out


def _table(out):
    return (out / "table.md").read_text()


def test_files_and_table(run):
    for name in ("table.md", "table.csv", "table.tex", "results.json", "reproduce.json",
                 "boxplot_trans.png", "convergence.png", "trajectories.png", "map.pgbm",
                 "map.yaml", "sequences/1-1/meta.yaml"):
        assert (run / name).exists(), name
    for png in ("boxplot_trans.png", "convergence.png", "trajectories.png"):
        assert (run / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    md = _table(run)
    assert "| AMCL |" in md and "| 1-1 |" in md.replace("| method | 1-1 |", "| 1-1 |")
    assert "\\begin{tabular}" in (run / "table.tex").read_text()


def _robust_index(e, stamps, thr=0.5, excursion=2.0):
    """Brute force: the first scan within ``thr`` after which no stretch beyond ``thr``
    lasts ``excursion`` seconds or more (-1 if none)."""
    for i in range(len(e)):
        if e[i] > thr:
            continue
        j, ok = i, True
        while j < len(e):
            if e[j] > thr:
                k = j
                while k < len(e) and e[k] > thr:
                    k += 1
                if stamps[min(k, len(e) - 1)] - stamps[j] >= excursion:
                    ok = False
                    break
                j = k
            else:
                j += 1
        if ok:
            return i
    return -1


def test_numbers_equal_an_independent_recomputation(run):
    """Both rules recomputed in plain numpy from the cached trajectories and the sequence's
    ground truth (groundtruth.tum interpolated at the scan stamps)."""
    from ogm2pgbm_jax.sim import load_sequence_dir

    res = json.loads((run / "results.json").read_text())
    seq = load_sequence_dir(run / "sequences" / "1-1")
    gt = seq.scan_groundtruth()
    stamps = np.asarray(seq.scan_stamps)
    rows = {}
    for line in (run / "table.csv").read_text().splitlines()[1:]:
        f = line.split(",")
        rows[(f[1], f[2], f[3], f[5], f[7])] = f
    for cell in res["cells"]:
        assert cell["sequence"] == "1-1" and cell["num_seeds"] == 3
        cache = run / "cache" / "1-1" / f"amcl-{cell['mode']}" / cell["cell_key"]
        t_paper, t_ok, t_all = [], [], []
        for i, s in enumerate(cell["metrics"]["seeds"]):
            with np.load(cache / f"seed{i:03d}.npz") as z:
                p = z["poses"].astype(np.float64)
                cov = z["covariances"] if cell["mode"] == "global" else None
            e = np.sqrt((p[:, 0] - gt[:, 0]) ** 2 + (p[:, 1] - gt[:, 1]) ** 2)
            dyaw = np.angle(np.exp(1j * (p[:, 2] - gt[:, 2])))
            # The robust rule; a global run from its first scan with x, y and yaw variances
            # all below 0.05 on (its claim: not yet localized before it).
            er = e.copy()
            if cov is not None:
                sure = np.flatnonzero((np.stack([cov[:, j, j] for j in range(3)], 1) < 0.05)
                                      .all(1))
                er[:sure[0] if sure.size else len(er)] = np.inf
            ok = np.nonzero(er <= 0.5)[0]
            k = _robust_index(er, stamps)
            first = ok[0] if ok.size else 0
            frm = k if k >= 0 else first
            lost = np.mean(er[first:] > 0.5) if ok.size else 1.0
            failed = k < 0 or stamps[k] - stamps[0] > 0.95 * (stamps[-1] - stamps[0]) \
                or lost > 0.05 or e[-1] > 0.5
            ok = np.nonzero(e <= 0.5)[0]            # the paper's rule below: every scan
            assert s["failed"] == failed and s["success"] == (not failed)
            assert s["trans_rmse_m"] == pytest.approx(math.sqrt(np.mean(e[frm:] ** 2)), rel=1e-9)
            assert s["rot_rmse_deg"] == pytest.approx(
                math.degrees(math.sqrt(np.mean(dyaw[frm:] ** 2))), rel=1e-6)
            assert s["time_lost_fraction"] == pytest.approx(lost)
            t_all.append(s["trans_rmse_m"])
            if not failed:
                t_ok.append(s["trans_rmse_m"])
            # The paper's rule.
            sp = s["paper"]
            if ok.size == 0:
                assert sp["trans_rmse_m"] is None and sp["failed"]
                continue
            k = ok[0]
            assert sp["convergence_time_s"] == pytest.approx(stamps[k] - stamps[0], abs=1e-9)
            assert sp["failed"] == bool(stamps[k] - stamps[0] > 0.95 * (stamps[-1] - stamps[0]))
            assert sp["trans_rmse_m"] == pytest.approx(math.sqrt(np.mean(e[k:] ** 2)), rel=1e-9)
            assert sp["rot_rmse_deg"] == pytest.approx(
                math.degrees(math.sqrt(np.mean(dyaw[k:] ** 2))), rel=1e-6)
            t_paper.append(sp["trans_rmse_m"])
        for rule, runs, vals in (("paper", "converged", t_paper), ("robust", "successful", t_ok),
                                 ("robust", "all", t_all)):
            if vals:
                row = rows[(rule, "amcl", cell["mode"], "trans_rmse", runs)]
                assert float(row[8]) == pytest.approx(100 * np.mean(vals), rel=1e-5)
                assert float(row[10]) == pytest.approx(100 * np.median(vals), rel=1e-5)


def test_provenance_is_recorded(run):
    import jax

    import ogm2pgbm_jax

    res = json.loads((run / "results.json").read_text())
    prov = res["provenance"]
    assert prov["version"] == ogm2pgbm_jax.__version__ and prov["jax"] == jax.__version__
    assert prov["device"] == str(jax.devices()[0]) and prov["num_devices"] == len(jax.devices())
    assert prov["git_revision"] == git_revision()
    for cell in res["cells"]:
        assert cell["provenance"]["version"] == ogm2pgbm_jax.__version__
        assert cell["config"]["max_particles"] == 5000  # the paper's AMCL
    assert res["config"]["seeds"] == 3 and res["config"]["duration"] == 4.0


def test_git_revision_reads_the_checkout(tmp_path):
    g = tmp_path / ".git"
    (g / "refs" / "heads").mkdir(parents=True)
    (g / "HEAD").write_text("ref: refs/heads/main\n")
    (g / "refs" / "heads" / "main").write_text("a" * 40 + "\n")
    assert git_revision(tmp_path / "src" / "x.py") == "a" * 40
    (g / "refs" / "heads" / "main").unlink()
    (g / "packed-refs").write_text("# pack-refs\n" + "b" * 40 + " refs/heads/main\n")
    assert git_revision(tmp_path / "x.py") == "b" * 40


def test_rerun_uses_the_cache_and_gives_the_same_table(run, capsys):
    before = _table(run)
    assert _run(run) == 0
    out = capsys.readouterr().out
    assert "0 cells computed, 6 from the cache" in out
    assert _table(run) == before


def test_killed_run_and_corrupt_entry_are_recomputed(run, tmp_path, capsys):
    """A copy of the finished run with one job's cells gone (a run killed while it ran) and
    one entry of another job damaged: the rerun recomputes exactly those, says so for the
    damaged one, and gives the same table."""
    out = tmp_path / "copy"
    shutil.copytree(run, out)
    res = json.loads((run / "results.json").read_text())
    cells = {c["mode"]: c for c in res["cells"]}
    gone = out / "cache" / "1-1" / "amcl-global" / cells["global"]["cell_key"]
    shutil.rmtree(gone)
    track = out / "cache" / "1-1" / "amcl-tracking" / cells["tracking"]["cell_key"]
    (track / "seed001.npz").write_bytes(b"not a zip file")
    for i in (0, 2):  # the other seeds of that job gone too: one batch of three again
        (track / f"seed{i:03d}.npz").unlink()
    capsys.readouterr()
    assert _run(out) == 0
    cap = capsys.readouterr()
    assert "corrupt" in cap.err and "seed001.npz" in cap.err and "recomputing" in cap.err
    assert "6 cells computed, 0 from the cache" in cap.out
    assert _table(out) == _table(run)
    again = json.loads((out / "results.json").read_text())
    assert again["cache_recomputed"] == [str(track / "seed001.npz")]


def test_cache_rejects_an_entry_of_another_key(tmp_path):
    msgs = []
    c = CellCache(tmp_path, log=msgs.append)
    c.save("1-1", "amcl", "tracking", "k1", 0, np.zeros((5, 3)))
    assert c.load("1-1", "amcl", "tracking", "k1", 0, 5) is not None
    p = c.path("1-1", "amcl", "tracking", "k1", 0)
    shutil.copy(p, c.path("1-1", "amcl", "tracking", "k1", 1))  # right file, wrong seed
    assert c.load("1-1", "amcl", "tracking", "k1", 1, 5) is None and "corrupt" in msgs[-1]
    assert c.load("1-1", "amcl", "tracking", "k1", 0, 6) is None  # wrong length


# --------------------------------------------------------------------------------------
# bad input: one line, exit 1
# --------------------------------------------------------------------------------------
def _one_line_error(capsys, argv):
    capsys.readouterr()
    assert main(argv) == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("ogm2pgbm-jax: error:"), err
    return err


def test_bad_building(tmp_path, capsys):
    bad = tmp_path / "model.obj"
    bad.write_text("v 0 0 0\n")
    err = _one_line_error(capsys, ["reproduce", "-o", str(tmp_path / "o"), "--building",
                                   str(bad)])
    assert "model.obj" in err and "neither an IFC model" in err
    err = _one_line_error(capsys, ["reproduce", "-o", str(tmp_path / "o"), "--building",
                                   str(tmp_path / "missing.ifc")])
    assert "no such file" in err
    # The right suffix but not a map / not an IFC model: the readers' one-line errors.
    (tmp_path / "notamap.yaml").write_text("hello: 1\n")
    err = _one_line_error(capsys, ["reproduce", "-o", str(tmp_path / "o"), "--building",
                                   str(tmp_path / "notamap.yaml")])
    assert "notamap.yaml" in err
    (tmp_path / "broken.ifc").write_text("ISO-10303-21;\nthis is not IFC\n")
    err = _one_line_error(capsys, ["reproduce", "-o", str(tmp_path / "o"), "--building",
                                   str(tmp_path / "broken.ifc")])
    assert "broken.ifc" in err
    assert not (tmp_path / "o" / "results.json").exists()


def test_zero_seeds(tmp_path, capsys):
    err = _one_line_error(capsys, ["reproduce", "-o", str(tmp_path / "o"), "--seeds", "0"])
    assert "--seeds" in err and "0" in err
    assert not (tmp_path / "o").exists()
    with pytest.raises(ParameterError, match="--sequences"):
        ReproduceConfig(sequences=("4-1",))


def test_output_of_another_configuration_is_refused(run, capsys):
    before = (run / "results.json").read_bytes()
    other = ["--sequences", "1-1", "--methods", "amcl", "--seeds", "2", "--duration", "4"]
    err = _one_line_error(capsys, ["reproduce", "-o", str(run), *other])
    assert "another configuration" in err and "--force" in err
    assert (run / "results.json").read_bytes() == before
    # --force lets it through (checked without running the job).
    check_output_dir(run, "some-other-fingerprint", force=True)
    with pytest.raises(ParameterError, match="another configuration"):
        check_output_dir(run, "some-other-fingerprint", force=False)


def test_quick_preset_and_paper_configs_match_the_files():
    from ogm2pgbm_jax.filters import amcl, gmcl

    q = ReproduceConfig.preset(quick=True)
    assert (q.seeds, q.duration, q.quick) == (5, 30.0, True)
    assert ReproduceConfig.preset().seeds == 30
    root = Path(__file__).resolve().parents[1] / "configs"
    cfg = ReproduceConfig()
    assert amcl(dict(cfg.amcl)).config == amcl(root / "amcl_paper.yaml").config
    assert gmcl(dict(cfg.gmcl)).config == gmcl(root / "gmcl_paper.yaml").config


def test_help_explains_units():
    r = subprocess.run([sys.executable, "-m", "ogm2pgbm_jax", "reproduce", "--help"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and "--quick" in r.stdout and "seconds" in r.stdout


def test_convergence_chart_with_failed_seeds_is_drawn_without_warnings(tmp_path):
    # Cells where the upper quartile falls between two failed seeds (inf - inf in numpy's
    # interpolation: a NaN whisker before) and one where all fail: bars, whiskers and
    # "failed" labels, and no numpy warning on the way.
    import warnings

    from ogm2pgbm_jax.eval import report

    def cell(method, seq, times):
        seeds = [{"failed": t is None, "convergence_time_s": t} for t in times]
        return {"method": method, "mode": "global", "sequence": seq, "num_seeds": len(times),
                "metrics": {"seeds": seeds, "summary": {"num_failed": sum(t is None for t in times)}}}

    cells = [cell("amcl", "1-1", [2.0, 3.0, 5.0, 4.0, None, None, None]), cell("gmcl", "1-1", [None] * 4),
             cell("amcl", "2-1", [1.0, 1.5, None, None, None])]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        report.convergence_chart(cells, ["1-1", "2-1"], tmp_path / "c.png")
    assert (tmp_path / "c.png").stat().st_size > 10_000


def test_gbl_and_gmcl_gbl_cells_resume_seed_by_seed(tmp_path, capsys):
    """GBL starts and GMCL+GBL seeds are seeds like the filters': with one entry of each
    cell gone, the rerun computes exactly those and restores them bit for bit."""
    args = ["--sequences", "1-1", "--methods", "gbl,gmcl+gbl", "--seeds", "2",
            "--gbl-starts", "3", "--duration", "4", "--no-progress"]
    out = tmp_path / "results"
    assert main(["reproduce", "-o", str(out), *args]) == 0
    table = _table(out)
    cache = out / "cache" / "1-1"
    gone = [next((cache / "gbl-tracking").glob("*")) / "seed001.npz",
            next((cache / "gmcl_gbl-global").glob("*")) / "seed000.npz"]
    before = [np.load(p)["poses"] for p in gone]
    for p in gone:
        p.unlink()
    capsys.readouterr()
    assert main(["reproduce", "-o", str(out), *args]) == 0
    text = capsys.readouterr().out
    # 2 computed (the two entries), the rest of the listed methods' (2 GBL starts, 1
    # GMCL+GBL seed) from the cache.
    assert "2 cells computed, 3 from the cache" in text
    for p, b in zip(gone, before):
        assert np.array_equal(np.load(p)["poses"], b)
    assert _table(out) == table
