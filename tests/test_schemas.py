"""The shipped protobuf code matches schemas/*.proto (regenerated with grpcio-tools)."""
from __future__ import annotations

import importlib.util
import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def _normalise(text: str) -> str:
    # the protoc/protobuf version stamp differs between grpcio-tools releases; the schema does not
    text = re.sub(r"# Protobuf Python Version: .*\n", "", text)
    return re.sub(r"ValidateProtobufRuntimeVersion\([^)]*\)", "ValidateProtobufRuntimeVersion(...)", text)


def test_generated_code_is_fresh(tmp_path):
    spec = importlib.util.spec_from_file_location("generate", ROOT / "schemas" / "generate.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules["generate"] = module
    spec.loader.exec_module(module)
    module.generate(tmp_path)
    shipped = ROOT / "phypush_data" / "_pb"
    fresh = sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*_pb2.py*"))
    assert fresh == sorted(p.relative_to(shipped) for p in shipped.rglob("*_pb2.py*"))
    for rel in fresh:
        assert _normalise((tmp_path / rel).read_text()) == _normalise((shipped / rel).read_text()), (
            f"{rel} is stale: run `python schemas/generate.py`")


def test_every_schema_file_starts_with_a_header_comment():
    for proto in (ROOT / "schemas" / "phypush" / "v1").glob("*.proto"):
        text = proto.read_text()
        assert text.startswith("//"), f"{proto.name} needs a header comment naming its channels"
