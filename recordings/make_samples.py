"""Regenerate the sample recordings in this folder (small; used by docs and tests).

    python recordings/make_samples.py

sample_sim.mcap: a few simulated Panda pushes (needs the simulator, phypush_data.sim) or, until it
exists, synthetic pushes from tests/factories.py.
"""
from __future__ import annotations

import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent


def main() -> None:
    sys.path.insert(0, str(HERE.parent / "tests"))
    from factories import write_pushes

    out = HERE / "sample_sim.mcap"
    out.unlink(missing_ok=True)
    write_pushes(out, 3, samples_per_push=200)
    print(out)


if __name__ == "__main__":
    main()
