"""``ogm2pgbm-jax simulate`` and ``ogm2pgbm-jax sequence``."""

import numpy as np
import pytest
import yaml
from test_sim_bag import SYNTH
from test_sim_sequence import make_sequence

from ogm2pgbm_jax.cli import main
from ogm2pgbm_jax.maps import builtin_map, save_map
from ogm2pgbm_jax.sim import load_sequence, save_sequence


def run(capsys, *argv):
    rc = main(list(argv))
    out, err = capsys.readouterr()
    return rc, out, err


def test_simulate_writes_a_sequence_directory(tmp_path, capsys):
    out = tmp_path / "seq"
    rc, text, _ = run(capsys, "simulate", "--world", "reality", "--agents", "2", "--seed", "5",
                      "--duration", "2", "-o", str(out), "--preview", "--bag", "ros1",
                      "--no-progress")
    assert rc == 0
    assert "overlap" in text and "wrote" in text
    meta = yaml.safe_load((out / "meta.yaml").read_text())
    assert meta["world"]["name"] == "reality" and meta["seed"] == 5
    assert meta["agents"]["count"] == 2 and meta["counts"]["scans"] == 80
    assert 0.0 < meta["overlap"] <= 1.0 and meta["lidar"]["num_beams"] == 1081
    assert meta["noise"]["lidar"]["range_sigma"] == 0.01
    for name in ("groundtruth.tum", "odometry.tum", "scans.npz", "imu.txt", "map.yaml",
                 "world.yaml", "world_solid.yaml", "agents.npz", "preview.png", "sequence.bag"):
        assert (out / name).exists(), name
    seq = load_sequence(out)
    bag = load_sequence(out / "sequence.bag")
    np.testing.assert_array_equal(bag.ranges, seq.ranges)
    np.testing.assert_array_equal(bag.scan_stamps, seq.scan_stamps)


def test_suite_writes_six_sequences(tmp_path, capsys, monkeypatch):
    bim = tmp_path / "map.yaml"
    save_map(builtin_map(), bim)
    cfg = tmp_path / "short.yaml"
    cfg.write_text("duration: 1.0\n")
    rc, text, _ = run(capsys, "simulate", str(bim), "--suite", "--config", str(cfg),
                      "-o", str(tmp_path / "suite"), "--preview", str(tmp_path / "png"),
                      "--no-progress")
    assert rc == 0
    lines = [ln for ln in text.splitlines() if "overlap" in ln]
    assert [ln.split()[0] for ln in lines] == ["1-1", "1-2", "2-1", "2-2", "3-1", "3-2"]
    for name in ("1-1", "1-2", "2-1", "2-2", "3-1", "3-2"):
        assert load_sequence(tmp_path / "suite" / name).num_scans == 40
        assert (tmp_path / "png" / f"{name}.png").exists()


@pytest.mark.parametrize("argv,msg", [
    (["--world", "atlantis"], "unknown world 'atlantis'; expected one of empty, reality, "
                              "disaster"),
    (["--duration", "0"], "duration must be a number of seconds > 0, got 0.0"),
    (["--duration", "-5"], "duration must be a number of seconds > 0, got -5.0"),
    (["--agents", "-2"], "num_agents must be an integer >= 0, got -2"),
])
def test_bad_options_are_one_line_errors(tmp_path, capsys, argv, msg):
    rc, _, err = run(capsys, "simulate", "-o", str(tmp_path / "x"), "--no-progress", *argv)
    assert rc == 1
    assert err.strip() == f"ogm2pgbm-jax: error: options: {msg}"
    assert not (tmp_path / "x").exists()        # nothing written before the error


def test_map_without_reachable_room(tmp_path, capsys):
    from test_sim_world import _corridors

    path = tmp_path / "narrow.yaml"
    save_map(_corridors(0.6), path)
    rc, _, err = run(capsys, "simulate", str(path), "-o", str(tmp_path / "x"), "--no-progress")
    assert rc == 1 and "no room is reachable by the robot" in err
    assert len(err.strip().splitlines()) == 1


def test_sequence_info_and_convert(tmp_path, capsys):
    seq = make_sequence()
    save_sequence(seq, tmp_path / "s")
    rc, text, _ = run(capsys, "sequence", "info", str(tmp_path / "s"))
    assert rc == 0 and "30 scans x 91 beams" in text
    rc, text, _ = run(capsys, "sequence", "convert", str(tmp_path / "s"), "-o",
                      str(tmp_path / "s.mcap"))
    assert rc == 0 and load_sequence(tmp_path / "s.mcap").num_scans == 30
    log = tmp_path / "x.log"
    log.write_text(SYNTH)
    rc, text, _ = run(capsys, "sequence", "convert", str(log), "-o", str(tmp_path / "c"),
                      "--max-range", "4")
    assert rc == 0 and np.isinf(load_sequence(tmp_path / "c").ranges[0, 3])
    rc, _, err = run(capsys, "sequence", "info", str(tmp_path / "s.mcap"), "--scan-topic",
                     "/nope")
    assert rc == 1 and "no sensor_msgs/LaserScan topic '/nope'" in err
