"""Pushes written with the recorder read back bit-identical (NaN and inf included)."""
from __future__ import annotations

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from factories import PERIOD_NS, ee_samples, header, session
from phypush_data.recording import Recorder, iter_pushes, read_recording
from phypush_data.records import (EndEffectorSamples, EventKind, Labels, MassSource, MuSource, ObjectTruthSamples,
                                  PushEvent, PushStatus)

floats = st.floats(allow_nan=True, allow_infinity=True, width=64)


def arrays(n: int, width: int | None):
    shape = (n,) if width is None else (n, width)
    return hnp.arrays(np.float64, shape, elements=floats)


@st.composite
def pushes(draw):
    n = draw(st.integers(1, 40))
    joints = draw(st.sampled_from([0, 1, 7]))
    t0 = draw(st.integers(0, 2**40))
    t = t0 + np.arange(n, dtype=np.int64) * PERIOD_NS
    ee = EndEffectorSamples(
        t_ns=t, position_m=draw(arrays(n, 3)), orientation_xyzw=draw(arrays(n, 4)),
        linear_velocity_mps=draw(arrays(n, 3)), angular_velocity_radps=draw(arrays(n, 3)),
        cmd_linear_velocity_mps=draw(arrays(n, 3)), cmd_angular_velocity_radps=draw(arrays(n, 3)),
        joint_position_rad=draw(arrays(n, joints)) if joints else None,
        joint_velocity_radps=draw(arrays(n, joints)) if joints else None)
    truth = None
    if draw(st.booleans()):
        truth = ObjectTruthSamples(
            t_ns=t, position_m=draw(arrays(n, 3)), orientation_xyzw=draw(arrays(n, 4)),
            linear_velocity_mps=draw(arrays(n, 3)), angular_velocity_radps=draw(arrays(n, 3)),
            com_acceleration_mps2=draw(arrays(n, 3)), push_force_n=draw(arrays(n, 3)),
            friction_force_n=draw(arrays(n, 3)), normal_force_n=draw(arrays(n, None)), net_force_n=draw(arrays(n, 3)))
    split = draw(st.integers(0, n - 1))  # write the samples as one or two blocks
    return ee, truth, split


def _slice(samples, a, b):
    fields = {k: (v[a:b] if isinstance(v, np.ndarray) else v) for k, v in vars(samples).items()}
    return type(samples)(**fields)


def _same(a, b) -> None:
    for name, value in vars(a).items():
        other = getattr(b, name)
        if value is None:
            assert other is None, name
            continue
        assert value.dtype == other.dtype or name == "t_ns", name
        # bit-identical: compare the raw bytes, so NaN == NaN and -0.0 != 0.0
        assert np.ascontiguousarray(value).tobytes() == np.ascontiguousarray(other).tobytes(), name


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.lists(pushes(), min_size=1, max_size=3), mu=st.one_of(st.none(), st.floats(0.01, 2.0)))
def test_roundtrip_bit_identical(tmp_path_factory, data, mu):
    path = tmp_path_factory.mktemp("rt") / "r.mcap"
    with Recorder(path, session()) as rec:
        for k, (ee, truth, split) in enumerate(data):
            lab = Labels(1.5, MassSource.SCALE, mu, MuSource.INCLINE if mu is not None else MuSource.UNKNOWN)
            h = header(k)
            h = type(h)(**{**vars(h), "labels": lab})
            with rec.push(h, t_start_ns=int(ee.t_ns[0])) as push:
                push.add_ee(_slice(ee, 0, split))
                push.add_ee(_slice(ee, split, None))
                if truth is not None:
                    push.add_truth(truth)
                push.add_event(PushEvent(int(ee.t_ns[0]), EventKind.CONTACT, sample_index=split))
                if k == 1:
                    push.fail("box_tipped")
    got = read_recording(path)
    assert got.integrity.ok and not got.integrity.truncated
    assert len(got.pushes) == len(data)
    for k, ((ee, truth, split), p) in enumerate(zip(data, got.pushes)):
        assert p.header.push_id == k and p.header.labels.mu == mu
        _same(ee, p.ee)
        if truth is None:
            assert p.truth is None
        else:
            _same(truth, p.truth)
        assert p.event(EventKind.CONTACT).sample_index == split
        assert p.status is (PushStatus.FAILED if k == 1 else PushStatus.OK)
    assert [p.header.push_id for p in iter_pushes(path)] == list(range(len(data)))


def test_session_and_header_fields_survive(tmp_path):
    path = tmp_path / "s.mcap"
    with Recorder(path, session()) as rec:
        with rec.push(header(7, mass_kg=2.25, mu=None)) as push:
            push.add_ee(_slice(ee_samples(5), 0, None))
            push.add_quality_flag("stale_samples")
    got = read_recording(path)
    assert got.session.settings == {"scene": "synthetic"} and got.session.software_version
    p = got.pushes[0]
    assert p.header == header(7, mass_kg=2.25, mu=None)
    assert p.header.labels.mu is None and p.quality_flags == ("stale_samples",)


def _tf_stamps_ns(path) -> list[int]:
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        return [tf.timestamp.ToNanoseconds() for *_, msg in reader.iter_decoded_messages(topics=["/tf"])
                for tf in msg.transforms]


def test_tf_stride_sets_the_viewer_transforms_and_never_the_pushes(tmp_path):
    ee = ee_samples(10)
    got = {}
    for stride in (0, 1, 4):
        path = tmp_path / f"tf{stride}.mcap"
        with Recorder(path, session(), tf_stride=stride) as rec:
            with rec.push(header(0)) as push:
                push.add_ee(ee)
        got[stride] = (_tf_stamps_ns(path), read_recording(path).pushes[0])
    assert got[0][0] == []  # 0: no /tf channel content at all
    assert got[1][0] == ee.t_ns.tolist()
    assert got[4][0] == ee.t_ns[[0, 4, 8]].tolist()  # every 4th sample, from the first
    for stride in (0, 1, 4):
        _same(ee, got[stride][1].ee)  # the push data does not depend on the viewer stride
