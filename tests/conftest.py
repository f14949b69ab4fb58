"""Project-wide test setup: make tests/factories.py importable from every test folder."""
import os
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
os.environ.setdefault("RERUN_ANALYTICS", "0")  # never phone home from tests
