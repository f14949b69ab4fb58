"""`phypush-data replay` writes .rrd files that Rerun verifies and that hold what was recorded."""
from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("rerun")

from factories import write_pushes  # noqa: E402
from phypush_cli.data import main  # noqa: E402
from phypush_data.recording import read_recording  # noqa: E402
from phypush_data.replay import blueprint as bp  # noqa: E402
from phypush_data.replay.pushes import PushEstimate, iter_replay_pushes  # noqa: E402
from phypush_data.replay.rerun_view import write_rrd  # noqa: E402
from replay_pushes import write_recording  # noqa: E402

LINKS = ("link0", "link1", "link2", "link3", "link4", "link5", "link6", "link7", "hand")
SIGNALS_ALWAYS = {f"{bp.VELOCITY}/ee_measured", f"{bp.VELOCITY}/ee_commanded", f"{bp.VELOCITY}/model_window",
                  f"{bp.VELOCITY}/contact", f"{bp.ACCELERATION}/ee", bp.OBJECT, bp.EE, bp.EE_PATH, bp.TABLE,
                  bp.LABELS, bp.EVENTS}
SIGNALS_SIM = {f"{bp.VELOCITY}/object", f"{bp.ACCELERATION}/object", f"{bp.FORCE}/push", f"{bp.FORCE}/friction",
               f"{bp.FORCE}/normal", f"{bp.FORCE}/net"}


@pytest.fixture(scope="module")
def recordings(tmp_path_factory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("recordings")
    return {"sim": write_recording(root / "sim.mcap", [(0.6, 0.3), (2.4, 0.55)]),
            "real": write_recording(root / "real.mcap", [(0.8, 0.34)], real=True)}


def _rerun(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "rerun", *args], capture_output=True, text=True, timeout=120)


def _printed_entities(rrd: Path) -> set[str]:
    out = _rerun("rrd", "print", str(rrd))
    assert out.returncode == 0, out.stderr
    return set(re.findall(r" - (/\S*) - data columns", out.stdout))


def _rows(rrd: Path, component: str = "") -> dict[str, int]:
    """Temporal rows per entity (of chunks carrying ``component``), read back with Rerun's reader."""
    from rerun.chunk import RrdReader

    rows: dict[str, int] = {}
    for chunk in RrdReader(rrd).stream():
        if chunk.is_static or not any(n.startswith(component) for n in chunk.to_record_batch().schema.names):
            continue
        rows[chunk.entity_path] = rows.get(chunk.entity_path, 0) + chunk.num_rows
    return rows


@pytest.mark.parametrize("kind", ["sim", "real"])
def test_replay_verifies_and_holds_every_recorded_sample(recordings, tmp_path, kind):
    rec_path = recordings[kind]
    out = tmp_path / f"{kind}.rrd"
    assert main(["replay", str(rec_path), "--out", str(out)]) == 0
    verify = _rerun("rrd", "verify", str(out))  # checks the footer too
    assert verify.returncode == 0, verify.stderr

    entities = _printed_entities(out)
    arm = {f"{bp.ROBOT}/{link}" for link in LINKS}
    assert SIGNALS_ALWAYS | arm <= entities
    if kind == "sim":
        assert SIGNALS_SIM <= entities
    else:  # no truth channel: no object signals or forces, and the object pose is an estimate
        assert not {e for e in entities if e.startswith(bp.FORCE) or e == f"{bp.VELOCITY}/object"}

    recorded = read_recording(rec_path).pushes
    rows, poses = _rows(out, "Scalars:"), _rows(out, "Transform3D:")
    n_samples = sum(len(p.ee) for p in recorded)
    assert rows[f"{bp.VELOCITY}/ee_measured"] == n_samples
    assert rows[f"{bp.VELOCITY}/ee_commanded"] == n_samples
    assert poses[bp.OBJECT] == poses[bp.EE] == poses[f"{bp.ROBOT}/hand"] == n_samples  # one pose per sample
    assert rows[f"{bp.VELOCITY}/model_window"] == 60 * len(recorded)
    assert rows[f"{bp.VELOCITY}/contact"] == len(recorded)
    from rerun.chunk import RrdReader

    assert RrdReader(out).blueprints(), "the default blueprint travels in the file"


def test_random_joints_are_not_drawn_as_an_arm(tmp_path):
    """factories' joints are noise: FK does not reach the recorded EE, so no links are drawn."""
    rec_path = tmp_path / "noise.mcap"
    write_pushes(rec_path, 2, 120)
    out = tmp_path / "noise.rrd"
    stats = write_rrd(iter_replay_pushes(rec_path), out)
    assert (stats.pushes, stats.samples, stats.with_robot) == (2, 240, 0)
    assert not {e for e in _rows(out, "Transform3D:") if e.startswith(bp.ROBOT)}


def _fake_estimate(push):
    """Attention shaped like the paper's claim: mass on the transient, friction on the steady phase."""
    t = np.arange(60)
    mass = np.exp(-0.5 * ((t - 8) / 4.0) ** 2)
    mu = np.exp(-0.5 * ((t - 45) / 8.0) ** 2)
    return PushEstimate(1.1, 0.33, mass / mass.sum(), mu / mu.sum())


def test_model_estimates_add_attention_maps_over_the_window(recordings, tmp_path):
    out = tmp_path / "model.rrd"
    stats = write_rrd(iter_replay_pushes(recordings["sim"]), out, estimate=_fake_estimate)
    assert stats.with_model == 2
    rows = _rows(out, "Scalars:")
    assert rows[f"{bp.ATTENTION}/mass"] == rows[f"{bp.ATTENTION}/friction"] == 2 * 60
    assert rows[f"{bp.ATTENTION}/phase_boundary"] == 2


def test_run_flag_uses_the_model_estimator(recordings, tmp_path, monkeypatch, capsys):
    import phypush_cli.replay as cli

    monkeypatch.setattr(cli, "model_estimator", lambda run: _fake_estimate)
    out = tmp_path / "run.rrd"
    assert main(["replay", str(recordings["sim"]), "--push", "1", "--run", str(tmp_path), "--out", str(out)]) == 0
    assert "model estimates for 1" in capsys.readouterr().out
    assert _rows(out)[f"{bp.ATTENTION}/mass"] == 60


def test_labels_text_shows_truth_estimate_and_attention_split(recordings):
    from phypush_data.replay.rerun_view import labels_markdown

    push = next(iter_replay_pushes(recordings["sim"]))
    text = labels_markdown(push, _fake_estimate(push))
    assert "0.600 kg" in text and "μ **0.300**" in text and "simulation" in text
    assert "mass attention on the transient" in text and "100 %" in text


def test_unknown_push_fails_cleanly_and_writes_nothing(recordings, tmp_path, capsys):
    out = tmp_path / "none.rrd"
    assert main(["replay", str(recordings["sim"]), "--push", "99", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "no push matched --push 99" in err and "pushes here: 0, 1" in err
    assert list(tmp_path.iterdir()) == []


def test_partly_unknown_pushes_warn(recordings, tmp_path, capsys):
    out = tmp_path / "some.rrd"
    assert main(["replay", str(recordings["sim"]), "--push", "0", "--push", "7", "--out", str(out)]) == 1
    assert "no push matched --push 7" in capsys.readouterr().err
    assert _rows(out)[f"{bp.VELOCITY}/ee_measured"] == 200


def test_without_rerun_replay_says_how_to_install(recordings, tmp_path):
    code = ("import sys; sys.modules['rerun'] = None; sys.modules['rerun.blueprint'] = None\n"
            "from phypush_cli.data import main\n"
            f"raise SystemExit(main(['replay', {str(recordings['sim'])!r}, '--out', {str(tmp_path / 'x.rrd')!r}]))")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert result.returncode == 2
    assert result.stderr.strip().count("\n") == 0, "one line"
    assert "pip install 'phypush[replay]'" in result.stderr
    assert not (tmp_path / "x.rrd").exists()


def test_importing_replay_modules_loads_no_rerun():
    code = ("import sys; import phypush_data.replay.pushes, phypush_data.replay.blueprint, "
            "phypush_data.replay.rerun_view, phypush_cli.replay; print('rerun' in sys.modules)")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert result.stdout.strip() == "False", result.stderr


def test_dataset_replay_streams_every_episode(recordings, tmp_path):
    convert = pytest.importorskip("phypush_data.convert").convert
    dataset = tmp_path / "ds"
    convert([recordings["sim"], recordings["real"]], dataset, workers=1)
    out = tmp_path / "ds.rrd"
    assert main(["replay", str(dataset), "--out", str(out)]) == 0
    assert _rerun("rrd", "verify", str(out)).returncode == 0
    rows = _rows(out)
    assert rows[f"{bp.VELOCITY}/ee_measured"] == 600  # 2 sim + 1 real push of 200 samples
    assert rows[f"{bp.FORCE}/normal"] == 400  # truth only for the simulated ones
    assert rows[f"{bp.VELOCITY}/model_window"] == 180


def test_run_flag_with_a_model_checkpoint(recordings, tmp_path):
    """An (untrained) estimator saved the way training saves it: replay shows its attention."""
    torch = pytest.importorskip("torch")
    checkpoint = pytest.importorskip("phypush_model.checkpoint")
    from phypush_model.config import RunConfig
    from phypush_model.model import PhyPushEstimator

    torch.manual_seed(0)
    run = tmp_path / "run"
    run.mkdir()
    checkpoint.atomic_torch_save(checkpoint.weights_payload(PhyPushEstimator(), RunConfig(), epoch=0), run / "best.pt")
    out = tmp_path / "model.rrd"
    assert main(["replay", str(recordings["real"]), "--run", str(run), "--out", str(out)]) == 0
    rows = _rows(out, "Scalars:")
    assert rows[f"{bp.ATTENTION}/mass"] == rows[f"{bp.ATTENTION}/friction"] == 60
