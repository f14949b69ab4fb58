"""Regenerate tests/golden/dataset-v1.0: a tiny dataset in format 1.0, as written by this build.

Run only when deliberately freezing a NEW golden format (write it to a new folder, e.g.
dataset-v1.1, and keep the old one): the point of a golden dataset is that later builds must
keep reading the bytes an earlier build wrote.

    .venv/bin/python tests/golden/make_dataset_v1.py [--out tests/golden/dataset-v1.0]
"""
from __future__ import annotations

import argparse
import shutil
import tempfile
from pathlib import Path

from phypush_data.convert import synthetic
from phypush_data.convert.build import convert
from phypush_data.real.incline import incline_labels
from phypush_data.recording import Recorder
from phypush_data.records import InclineMeasurement, Source

HERE = Path(__file__).resolve().parent
# (push id, mass kg, μ): seen, ood_m, ood_mu, ood_m_mu, seen, seen
SIM_PUSHES = [(0, 0.5, 0.3), (1, 2.5, 0.3), (2, 1.0, 0.6), (3, 2.8, 0.65), (4, 1.5, 0.2), (5, 0.3, 0.45)]


def write_sim(path: Path) -> None:
    with Recorder(path, synthetic.session(Source.SIM, lab="golden")) as rec:
        for pid, m, mu in SIM_PUSHES:
            header, ee, truth, events = synthetic.push(pid, seed=1, mass_kg=m, mu=mu)
            with rec.push(header, t_start_ns=int(ee.t_ns[0])) as w:
                for e in events:
                    w.add_event(e)
                w.add_ee(ee)
                w.add_truth(truth)
        header, ee, truth, events = synthetic.push(6, seed=1, mass_kg=1.0, mu=0.3)
        with rec.push(header, t_start_ns=int(ee.t_ns[0])) as w:  # a failed push: kept, flagged, no window
            w.add_ee(ee)
            w.add_truth(truth)
            w.fail("box_tipped")
        header, ee, truth, events = synthetic.push(7, seed=1, mass_kg=1.0, mu=0.3, contact_index=140)
        with rec.push(header, t_start_ns=int(ee.t_ns[0])) as w:  # contact too late for a 60-sample window
            for e in events:
                w.add_event(e)
            w.add_ee(ee)
            w.add_truth(truth)


def write_real(path: Path) -> None:
    measurement = InclineMeasurement(theta_deg=33.0, distance_m=1.07, times_s=(0.91, 0.93, 0.90))
    labels = incline_labels(measurement, mass_kg=0.498)
    with Recorder(path, synthetic.session(Source.REAL, lab="golden")) as rec:
        for pid in range(2):
            header, ee, _, _ = synthetic.push(pid, seed=2, source=Source.REAL, n_samples=300, contact_index=150,
                                              noise_mps=0.002, mass_kg=0.498, mu=labels.mu)
            from dataclasses import replace

            with rec.push(replace(header, labels=labels), t_start_ns=int(ee.t_ns[0])) as w:
                w.add_ee(ee)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, default=HERE / "dataset-v1.0")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        write_sim(Path(tmp) / "golden-sim.mcap")
        write_real(Path(tmp) / "golden-real.mcap")
        if args.out.exists():
            shutil.rmtree(args.out)
        report = convert([Path(tmp)], args.out, workers=1, name="phypush-golden-v1.0", license="CC0-1.0")
    print(f"{args.out}: content id {report.content_id}, {report.counts['episodes']} pushes, "
          f"{report.counts['windows']} windows")


if __name__ == "__main__":
    main()
