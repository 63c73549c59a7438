"""The command line, called in-process: outputs written, user errors on one line, exit 2."""

import pytest

from irmap.cli import main
from irmap.dataset import load
from irmap_robot.config import default_config_path


def test_simulate_references_writes_a_loadable_dataset(tmp_path, capsys):
    out = tmp_path / "refs.npz"
    assert main(["simulate", "references", "--rig", "dual", "--step-cm", "10", "--seed", "3", "-o", str(out), "-q"]) == 0
    printed = capsys.readouterr().out
    assert "seed 3" in printed and "maximum detectable range" in printed
    ds = load(out)
    assert ds.n_sensors == 2 and ds.meta["seed"] == 3 and ds.meta["step_cm"] == pytest.approx(10)


def test_ranges_prints_each_type(capsys):
    assert main(["ranges", "-q"]) == 0
    out = capsys.readouterr().out
    for kind in ("plane", "corner", "edge", "cylinder"):
        assert kind in out


def _bad_sensor(tmp_path, old, new):
    path = tmp_path / "sensor.yaml"
    path.write_text(default_config_path("sensor.yaml").read_text().replace(old, new))
    return str(path)


@pytest.mark.parametrize("old,new,key", [
    ("  floor_v: 0.0", "  floor_v: 0.0\n  gian_v_m2: 3", "electronics.gian_v_m2: unknown key"),
    ("separation_cm: 11.0", "separation_cm: -11.0", "turntable.separation_cm"),
    ("gain_v_m2: 0.5", "gain_v_m2: .nan", "electronics.gain_v_m2: expected a finite number"),
])
def test_bad_config_is_one_line_naming_the_key(tmp_path, capsys, old, new, key):
    code = main(["ranges", "--sensor", _bad_sensor(tmp_path, old, new), "-q"])
    err = capsys.readouterr().err
    assert code == 2
    assert key in err and err.startswith("irmap: error: ") and err.count("\n") == 1
    assert "Traceback" not in err


@pytest.mark.parametrize("argv", [
    ["simulate", "references", "--step-cm", "-2.5"],
    ["simulate", "paper-a", "--seed", "nan"],
    ["simulate", "nonsense"],
])
def test_bad_arguments_exit_2(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    assert "error" in capsys.readouterr().err


def test_progress_counts_a_stream_of_unknown_length_and_writes_one_line_off_a_terminal(monkeypatch):
    import io

    from irmap import progress
    from irmap.progress import Progress

    clock = iter([10.0, 10.0, 10.05, 10.3] + [11.0] * 20)       # seconds, as perf_counter reads them
    monkeypatch.setattr(progress.time, "perf_counter", lambda: next(clock))
    class Terminal(io.StringIO):
        def isatty(self):
            return True

    log = io.StringIO()
    p = Progress(log)
    for k in range(1, 6):
        p(k, None, "replay")
    p(5, 5, "replay")
    assert log.getvalue().count("\n") == 1 and "5/5" in log.getvalue()
    clock = iter([10.0, 10.05, 10.3])
    tty = Terminal()
    p = Progress(tty)
    p(1, None, "replay")                     # drawn: the first call of a label
    p(2, None, "replay")                     # not drawn: 0.05 s after the last
    p(3, None, "replay")                     # drawn, with its rate: 3 in 0.3 s
    out = tty.getvalue()
    assert out.startswith("\rreplay") and "1 (" in out and "2 (" not in out and "3 (10/s)" in out
