"""Checkpoints: bit-identical round trip, atomic replacement, clear errors on bad files."""

import json
import zipfile

import numpy as np
import pytest

from pyotm.errors import UserError
from pyotm.output import checkpoint
from pyotm.output.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from pyotm.state import MaterialPoints, Nodes


def make_state(seed=0):
    rng = np.random.default_rng(seed)
    nodes = Nodes.at_rest(rng.random((30, 3)))
    nodes.v = rng.standard_normal((30, 3))
    nodes.mass = rng.random(30)
    nodes.fixed[::4] = True
    nodes.prescribed_velocity = rng.standard_normal((30, 3))
    mp = MaterialPoints.undeformed(rng.random((50, 3)), rng.random(50) * 1e-9, 7900.0, 2e-3)
    mp.F = mp.F + 1e-3 * rng.standard_normal((50, 3, 3))
    mp.stress = rng.standard_normal((50, 3, 3)) * 1e8
    mp.energy_density = rng.random(50)
    mp.failed[::7] = True
    mp.internal = {"plastic_strain": rng.random(50), "temperature": 300 + rng.random(50),
                   "Fp": np.tile(np.eye(3), (50, 1, 1)), "flag": rng.integers(0, 3, 50)}
    return nodes, mp


def assert_identical(a, b):
    assert a.dtype == b.dtype and a.shape == b.shape
    assert a.tobytes() == b.tobytes()  # bit for bit (NaN payloads, signed zeros included)


def test_round_trip_is_bit_identical(tmp_path):
    nodes, mp = make_state()
    mp.energy_density[0] = np.nan
    mp.stress[1, 0, 0] = -0.0
    extra = {"witness_history": np.linspace(0.0, 1.0, 7),
             "rng_state": np.arange(4, dtype=np.uint64), "dt": 1.0e-9 / 3.0, "n_fragments": 17,
             "drive": {"name": "pressure", "p0_Pa": 2.5e9, "times_s": [0.0, 1e-6]},
             "label": "cap", "done": False, "np_scalar": np.float64(0.1)}
    path = save_checkpoint(tmp_path / "checkpoint.npz", nodes=nodes, material_points=mp,
                           time=1.2345678901234567e-5, step=12345, extra=extra)
    nodes2, mp2, time, step, extra2 = load_checkpoint(path)
    assert time == 1.2345678901234567e-5 and step == 12345
    for name in ("x", "v", "mass", "fixed", "prescribed_velocity"):
        assert_identical(getattr(nodes, name), getattr(nodes2, name))
    for name in ("x", "mass", "volume", "volume0", "F", "stress", "energy_density", "failed",
                 "spacing"):
        assert_identical(getattr(mp, name), getattr(mp2, name))
    assert mp2.internal.keys() == mp.internal.keys()
    for name in mp.internal:
        assert_identical(mp.internal[name], mp2.internal[name])
    assert extra2.keys() == extra.keys()
    assert_identical(extra2["witness_history"], extra["witness_history"])
    assert_identical(extra2["rng_state"], extra["rng_state"])
    assert extra2["dt"] == extra["dt"] and type(extra2["dt"]) is float
    assert extra2["n_fragments"] == 17 and extra2["drive"] == extra["drive"]
    assert extra2["label"] == "cap" and extra2["done"] is False and extra2["np_scalar"] == 0.1
    # loaded arrays are ordinary writable C arrays that the kernels can take without copies
    assert mp2.F.flags.c_contiguous and mp2.F.flags.writeable


def test_file_is_plain_npz_without_pickle(tmp_path):
    nodes, mp = make_state()
    path = save_checkpoint(tmp_path / "c.npz", nodes=nodes, material_points=mp, time=0.0, step=0,
                           extra={"h": np.ones(2)})
    with np.load(path, allow_pickle=False) as npz:
        names = set(npz.files)
        meta = json.loads(str(npz["__metadata__"]))
    assert {"nodes/x", "material_points/F", "material_points.internal/plastic_strain",
            "extra/h"} <= names
    assert meta["format"] == "pyotm-checkpoint" and meta["step"] == 0


def test_crash_mid_write_keeps_previous_checkpoint(tmp_path, monkeypatch):
    nodes, mp = make_state()
    path = tmp_path / "checkpoint.npz"
    save_checkpoint(path, nodes=nodes, material_points=mp, time=1.0, step=10, extra={})
    good = path.read_bytes()

    real_savez = np.savez

    def savez_then_crash(file, *args, **kwargs):
        real_savez(file, *args, **kwargs)   # the temporary file is (partly) written ...
        file.write(b"garbage")
        raise KeyboardInterrupt             # ... and then the run is killed

    monkeypatch.setattr(checkpoint.np, "savez", savez_then_crash)
    nodes.x += 1.0
    with pytest.raises(KeyboardInterrupt):
        save_checkpoint(path, nodes=nodes, material_points=mp, time=2.0, step=20, extra={})
    assert path.read_bytes() == good
    assert [p.name for p in tmp_path.iterdir()] == ["checkpoint.npz"]  # temp file removed
    assert load_checkpoint(path)[2:4] == (1.0, 10)


def test_corrupt_truncated_missing_files_raise_clear_error(tmp_path):
    nodes, mp = make_state()
    path = save_checkpoint(tmp_path / "c.npz", nodes=nodes, material_points=mp, time=0.0, step=1,
                           extra={})
    raw = path.read_bytes()
    (tmp_path / "truncated.npz").write_bytes(raw[: len(raw) // 2])
    flipped = bytearray(raw)
    offset = raw.index(b"material_points/F") + 500  # inside the stored F array
    flipped[offset] ^= 0xFF
    (tmp_path / "flipped.npz").write_bytes(bytes(flipped))
    (tmp_path / "text.npz").write_text("not a checkpoint")
    np.savez(tmp_path / "other.npz", a=np.zeros(3))
    for name in ("truncated.npz", "flipped.npz", "text.npz", "other.npz", "missing.npz"):
        with pytest.raises(CheckpointError, match=name):
            load_checkpoint(tmp_path / name)
    assert issubclass(CheckpointError, UserError)
    with zipfile.ZipFile(tmp_path / "flipped.npz") as z:
        assert z.testzip() is not None  # the flip really is inside a stored member


def test_wrong_version_and_unstorable_extra(tmp_path):
    nodes, mp = make_state()
    path = save_checkpoint(tmp_path / "c.npz", nodes=nodes, material_points=mp, time=0.0, step=1,
                           extra={})
    with np.load(path) as npz:
        data = dict(npz)
    meta = json.loads(str(data["__metadata__"]))
    meta["version"] = 99
    data["__metadata__"] = np.array(json.dumps(meta))
    np.savez(tmp_path / "v99.npz", **data)
    with pytest.raises(CheckpointError, match="version 99"):
        load_checkpoint(tmp_path / "v99.npz")
    with pytest.raises(ValueError, match="JSON"):
        save_checkpoint(tmp_path / "d.npz", nodes=nodes, material_points=mp, time=0.0, step=1,
                        extra={"f": object()})
    assert not (tmp_path / "d.npz").exists()


def test_random_bytes_and_empty_file_are_named_as_not_a_checkpoint(tmp_path):
    """np.load takes bytes that are not a zip archive for a pickle; the message says what the
    file is not, and nothing about pickles."""
    rng = np.random.default_rng(3)
    (tmp_path / "random.npz").write_bytes(rng.integers(0, 256, 4096, dtype=np.uint8).tobytes())
    (tmp_path / "empty.npz").write_bytes(b"")
    np.save(tmp_path / "array.npy", np.zeros(3))
    for name in ("random.npz", "empty.npz", "array.npy"):
        with pytest.raises(CheckpointError, match=rf"{name}' is not a pyotm checkpoint: it is not an "
                                                  r"\.npz \(zip\) archive") as info:
            load_checkpoint(tmp_path / name)
        assert "pickle" not in str(info.value)
