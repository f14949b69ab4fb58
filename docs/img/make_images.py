"""Regenerate the README's replay images from simulated pushes (run from the repository root):

    RERUN_ANALYTICS=0 .venv/bin/python docs/img/make_images.py

Needs MuJoCo (the simulator). The Rerun screenshot needs a Vulkan device: a GPU, or Mesa's
software rasterizer (Debian/Ubuntu: ``apt-get install mesa-vulkan-drivers``); without one that
image is skipped and the static figures are still written. Writes into docs/img/:

- ``replay_rerun.png``: the Rerun viewer (headless, 1920x1080) on ``phypush-data replay`` of one
  simulated push, time cursor in the model window;
- ``replay_static.png``: the same push as a static figure (``inspect --plot`` of a one-push file);
- ``inspect_plot_dataset.png``: ``inspect DATASET --plot`` of 600 simulated pushes;
- with ``--run RUN`` (a trained model run folder) also ``replay_attention.png`` and
  ``replay_attention_static.png``: the same push with the model's estimate and both attention maps.
"""
from __future__ import annotations

import argparse
import contextlib
import shutil
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

from phypush_data.convert import convert
from phypush_data.recording import Recorder
from phypush_data.records import SessionInfo, Source
from phypush_data.replay.plots import plot_path, push_figure
from phypush_data.replay.pushes import Selection, iter_replay_pushes
from phypush_data.replay.rerun_view import write_rrd
from phypush_data.sim.generate import write_simulated
from phypush_data.sim.push import PushConfig, sample_push_params, simulate_pushes

OUT = Path(__file__).resolve().parent
SEED = 7
SHOWN = [(0.6, 0.30), (1.8, 0.45), (2.6, 0.60)]  # mass kg, mu of the pushes in the replay images
SHOWN_PUSH = "1"
DATASET_PUSHES = 600


def record(path: Path, params, config: PushConfig) -> Path:
    info = SessionInfo(robot_model="franka_panda", controller="sim_intvelocity", sample_rate_hz=100.0,
                       source=Source.SIM, lab="docs")
    with contextlib.chdir(path.parent):  # MuJoCo writes MUJOCO_LOG.TXT into the working folder
        pushes = simulate_pushes(config, params, seed=SEED)
    with Recorder(path, info, overwrite=True) as rec:
        write_simulated(rec, pushes)
    return path


def rerun_screenshot(rrd: Path, t_s: float, out_png: Path) -> bool:
    from rerun.experimental import ViewerClient

    exe = Path(sys.executable).with_name("rerun")
    try:
        viewer = ViewerClient.spawn(headless=True, port=9897, hide_welcome_screen=True,
                                    executable_path=str(exe) if exe.exists() else None)
    except Exception as exc:  # noqa: BLE001 - no Vulkan device: skip this image, say why
        print(f"skipped {out_png.name}: the headless viewer did not start ({exc})")
        return False
    try:
        viewer.open(str(rrd))
        deadline = time.monotonic() + 30
        while viewer.get_state().loading and time.monotonic() < deadline:
            time.sleep(0.5)
        viewer.set_time("time", duration=t_s, play_state="paused")
        for _ in range(6):  # headless frames run on request: let the start-up notices time out
            viewer.take_screenshot(max_size=64)
            time.sleep(1.5)
        viewer.save_screenshot(str(out_png))
    finally:
        viewer.quit()
    return True


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--run", type=Path, help="trained model run: also write the attention images")
    args = parser.parse_args()
    config = PushConfig()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        shown = [replace(sample_push_params(config, SEED, i), mass_kg=m, mu=mu) for i, (m, mu) in enumerate(SHOWN)]
        rec = record(tmp / "shown.mcap", shown, config)
        push = next(iter_replay_pushes(rec, Selection((SHOWN_PUSH,))))
        push_figure(push, OUT / "replay_static.png")
        print(f"wrote {OUT / 'replay_static.png'}")
        rrd = tmp / "shown.rrd"
        write_rrd(iter_replay_pushes(rec, Selection((SHOWN_PUSH,))), rrd)
        mid_window_s = float(push.signals.t_s[(push.window.start + push.window.stop) // 2])
        if rerun_screenshot(rrd, mid_window_s, tmp / "rerun.png"):
            shutil.copyfile(tmp / "rerun.png", OUT / "replay_rerun.png")
            print(f"wrote {OUT / 'replay_rerun.png'}")
        if args.run is not None:
            from phypush_cli.replay import model_estimator

            estimate = model_estimator(args.run)
            push_figure(push, OUT / "replay_attention_static.png", estimate(push))
            write_rrd(iter_replay_pushes(rec, Selection((SHOWN_PUSH,))), rrd, estimate=estimate)
            if rerun_screenshot(rrd, mid_window_s, tmp / "attention.png"):
                shutil.copyfile(tmp / "attention.png", OUT / "replay_attention.png")
            print(f"wrote the attention images from {args.run}")
        many = [sample_push_params(config, SEED, 1000 + i) for i in range(DATASET_PUSHES)]
        convert([record(tmp / "many.mcap", many, config)], tmp / "dataset")
        plot_path(tmp / "dataset", OUT / "inspect_plot_dataset.png")
        print(f"wrote {OUT / 'inspect_plot_dataset.png'}")


if __name__ == "__main__":
    main()
