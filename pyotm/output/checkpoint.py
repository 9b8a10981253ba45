"""Restartable checkpoints: the whole state in one ``.npz``, written atomically, no pickle.

Layout of the archive (``np.savez``, uncompressed, so arrays round-trip bit for bit):

- ``nodes/<field>``: every array field of ``Nodes``;
- ``material_points/<field>``: every array field of ``MaterialPoints``;
- ``material_points.internal/<name>``: the ``internal`` state arrays;
- ``extra/<name>``: the numpy arrays of ``extra``;
- ``__metadata__``: a 0-d unicode array holding JSON: format version, time, step and the
  non-array ``extra`` values (numbers, strings, bools, None, JSON-able lists and dicts).

The file is first written to a temporary file in the same directory, fsynced and renamed onto
``path`` (``atomic_write``): a crash mid-write leaves the previous checkpoint intact.

A run on several MPI ranks writes its checkpoint in pieces (:func:`save_distributed_checkpoint`),
in a run directory:

- ``checkpoint/S/rank0003.npz`` (every rank): its own material points, ``material_points/``
  and ``material_points.internal/`` as above, and ``global_ids``, their indices in the body;
- ``checkpoint/S/nodes.npz`` (rank 0): ``nodes/``, ``extra/`` and the metadata's ``extra``;
- ``checkpoint.json`` (rank 0, last): the manifest, format, version, ranks, time, step, slot,
  the number of points and the files, relative to the run directory.

``S`` is one of two slots, ``0`` and ``1``: a checkpoint goes into the slot the manifest does
not name, and only the manifest's atomic replacement, after every piece is written, makes it
the checkpoint; a crash before that leaves the previous checkpoint, with its slot, whole.
:func:`load_checkpoint` of the manifest (or of the run directory) assembles the body from the
pieces by their global ids, so any number of ranks resumes it; :func:`load_checkpoint_share`
gives each of several ranks a share of the pieces instead, none the whole body.
"""

from __future__ import annotations

import dataclasses
import json
import zipfile
from pathlib import Path

import numpy as np

from pyotm.errors import UserError
from pyotm.output.rundir import atomic_write, on_ranks, record_output, remove_output
from pyotm.state import MaterialPoints, Nodes

FORMAT = "pyotm-checkpoint"
VERSION = 2
#: versions this module reads: 1 kept the solver's per-node and per-point arrays in ``extra``
#: (``Simulation.restore`` moves them into the dataclasses), 2 has them as their fields
READABLE_VERSIONS = (1, 2)
_META = "__metadata__"
_NODES = "nodes/"
_MP = "material_points/"
_INTERNAL = "material_points.internal/"
_EXTRA = "extra/"
_GLOBAL_IDS = "global_ids"

#: the checkpoint of a one-process run, in its run directory
CHECKPOINT = "checkpoint.npz"
#: the manifest of a distributed run's checkpoint, and the folder of its two slots of pieces
MANIFEST = "checkpoint.json"
PIECES_DIR = "checkpoint"
SLOTS = ("0", "1")
#: the format of the manifest and of its pieces
DISTRIBUTED_FORMAT = "pyotm-checkpoint-ranks"
PIECE_FORMAT = "pyotm-checkpoint-piece"
DISTRIBUTED_VERSION = 1
_NODES_PIECE = "nodes.npz"


class CheckpointError(UserError):
    """The file is not a readable pyotm checkpoint (truncated, corrupt, or another format)."""


def save_checkpoint(path, *, nodes: Nodes, material_points: MaterialPoints, time: float,
                    step: int, extra: dict | None = None) -> Path:
    """Write the state at ``time`` [s] after ``step`` steps to ``path`` atomically.

    ``extra`` maps names to numpy arrays (stored as arrays) or to JSON-able values (numbers,
    strings, lists, dicts; stored in the metadata).  Returns ``Path(path)``.
    """
    arrays, extra_json = _arrays(nodes, material_points, extra)
    return _save(path, arrays, {"format": FORMAT, "version": VERSION, "time": float(time),
                                "step": int(step), "extra": extra_json})


def _arrays(nodes: Nodes | None, material_points: MaterialPoints | None,
            extra: dict | None) -> tuple[dict, dict]:
    """The archive's arrays of ``nodes``, ``material_points`` and the arrays of ``extra``, and
    the other values of ``extra`` (JSON-able, for the metadata)."""
    arrays = {}
    for prefix, obj in ((_NODES, nodes), (_MP, material_points)):
        if obj is None:
            continue
        for f in dataclasses.fields(obj):
            value = getattr(obj, f.name)
            if isinstance(value, np.ndarray):
                arrays[prefix + f.name] = value
    if material_points is not None:
        for name, value in material_points.internal.items():
            arrays[_INTERNAL + name] = np.asarray(value)
    extra_json = {}
    for name, value in (extra or {}).items():
        if isinstance(value, np.ndarray):
            arrays[_EXTRA + name] = value
        else:
            extra_json[name] = value.item() if isinstance(value, np.generic) else value
    return arrays, extra_json


def _save(path, arrays: dict, meta: dict) -> Path:
    """``arrays`` and the JSON ``meta`` as an uncompressed ``.npz`` at ``path``, atomically."""
    path = Path(path)
    try:
        meta_text = json.dumps(meta)
    except TypeError as exc:
        raise ValueError(f"extra holds a value that is neither a numpy array nor JSON-able: "
                         f"{exc}") from exc
    for name, a in arrays.items():
        if a.dtype.hasobject:
            raise ValueError(f"checkpoint array '{name}' has dtype object; it cannot be stored "
                             f"without pickle")
    with atomic_write(path) as f:
        np.savez(f, **{_META: np.array(meta_text)}, **arrays)
    return path


def load_checkpoint(path):
    """Read a checkpoint: returns ``(nodes, material_points, time, step, extra)``.

    ``path``: a ``checkpoint.npz``, the ``checkpoint.json`` manifest of a distributed run's
    pieces (the whole body assembled from them, in its order), or a run directory, whose
    checkpoint :func:`find_checkpoint` says. Raises ``CheckpointError`` (a ``UserError``)
    naming the file if it is missing, truncated, corrupt, or not a pyotm checkpoint of a known
    version (a piece among them, or one of another checkpoint than its manifest's).
    """
    path = Path(path)
    if path.is_dir():
        found = find_checkpoint(path)
        if found is None:
            raise CheckpointError(f"cannot read checkpoint '{path / CHECKPOINT}': there is no "
                                  f"checkpoint in {path}")
        path = found
    if path.suffix == ".json":
        return _load_pieces(path)
    data, meta = _read(path)
    try:
        if meta.get("format") != FORMAT or meta.get("version") not in READABLE_VERSIONS:
            raise ValueError(f"format {meta.get('format')!r} version {meta.get('version')!r}, "
                             f"expected {FORMAT!r} version "
                             f"{' or '.join(map(str, READABLE_VERSIONS))}")
        nodes = Nodes(**_take(data, _NODES))
        internal = _take(data, _INTERNAL)
        material_points = MaterialPoints(**_take(data, _MP), internal=internal)
        extra = {**_take(data, _EXTRA), **meta["extra"]}
        if data:
            raise ValueError(f"unknown arrays {sorted(data)}")
        if meta["version"] == 1:
            _from_version_1(nodes, material_points, extra)
        return nodes, material_points, meta["time"], meta["step"], extra
    except (KeyError, TypeError, ValueError) as exc:
        raise CheckpointError(f"'{path}' is not a valid pyotm checkpoint: {exc!r}") from exc


def _read(path: Path) -> tuple[dict, dict]:
    """The arrays (all read, so CRC-checked) and the metadata of the ``.npz`` ``path``."""
    try:
        with open(path, "rb") as f:
            magic = f.read(4)
    except OSError as exc:
        raise CheckpointError(f"cannot read checkpoint '{path}': {exc.strerror or exc}") from None
    if magic != b"PK\x03\x04":  # np.load would take other bytes for a pickle or a .npy file
        raise CheckpointError(f"'{path}' is not a pyotm checkpoint: it is not an .npz (zip) "
                              f"archive" + (" (the file is empty)" if not magic else ""))
    try:
        with np.load(path, allow_pickle=False) as npz:
            data = {name: npz[name] for name in npz.files}  # reads (and CRC-checks) everything
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, KeyError) as exc:
        raise CheckpointError(f"cannot read checkpoint '{path}': {exc}") from exc
    try:
        meta = json.loads(str(data.pop(_META)))
        if not isinstance(meta, dict):
            raise ValueError("its metadata is not a JSON object")
    except (KeyError, TypeError, ValueError) as exc:
        raise CheckpointError(f"'{path}' is not a valid pyotm checkpoint: {exc!r}") from exc
    return data, meta


# ------------------------------------------------------------------ the checkpoint of a run
def save_distributed_checkpoint(run_dir, ranks, *, nodes: Nodes,
                                material_points: MaterialPoints, global_ids, time: float,
                                step: int, extra: dict | None = None) -> Path:
    """The checkpoint of a run on several MPI ``ranks`` (a :class:`pyotm.distributed.Ranks`)
    in the run directory ``run_dir``; every rank calls it. Each rank saves its own
    ``material_points`` with their ``global_ids`` (indices in the body), rank 0 the ``nodes``
    and ``extra``, into the slot the manifest does not name; then rank 0 writes the manifest
    ``checkpoint.json`` and removes the ``checkpoint.npz`` of one process it supersedes (a run
    resumed on several ranks). Rank 0 records every name in the run directory's manifest
    before any rank writes it; an error on any rank stops them all before the manifest is
    replaced (:func:`~pyotm.output.rundir.on_ranks`). Returns the manifest's path, which
    :func:`load_checkpoint` reads. A one-process run saves ``checkpoint.npz``
    (:func:`save_checkpoint`) and :func:`remove_distributed_checkpoint`."""
    run_dir = Path(run_dir)
    slot = ranks.bcast(on_ranks(ranks, lambda: _prepare_slot(run_dir, ranks.size),
                                root_only=True))
    folder = run_dir / PIECES_DIR / slot
    meta = {"format": PIECE_FORMAT, "version": DISTRIBUTED_VERSION, "time": float(time),
            "step": int(step), "ranks": ranks.size}

    def save_mine():
        arrays, _ = _arrays(None, material_points, None)
        arrays[_GLOBAL_IDS] = np.asarray(global_ids, dtype=np.int64)
        _save(folder / _piece_name(ranks.rank), arrays, {**meta, "rank": ranks.rank})
        if ranks.is_root:
            arrays, extra_json = _arrays(nodes, None, extra)
            _save(folder / _NODES_PIECE, arrays, {**meta, "rank": None, "extra": extra_json})

    on_ranks(ranks, save_mine)
    counts = ranks.gather(len(material_points))

    def commit():
        manifest = {"format": DISTRIBUTED_FORMAT, "version": DISTRIBUTED_VERSION,
                    "ranks": ranks.size, "time": float(time), "step": int(step), "slot": slot,
                    "n_points": int(sum(counts)), "points": [int(c) for c in counts],
                    "nodes": f"{PIECES_DIR}/{slot}/{_NODES_PIECE}",
                    "pieces": [f"{PIECES_DIR}/{slot}/{_piece_name(r)}" for r in range(ranks.size)]}
        write_manifest(run_dir / MANIFEST, manifest)
        remove_output(run_dir / CHECKPOINT)

    on_ranks(ranks, commit, root_only=True)
    return run_dir / MANIFEST


def remove_distributed_checkpoint(run_dir) -> None:
    """Remove the manifest and the pieces of a distributed checkpoint of ``run_dir`` that pyotm
    recorded writing, the manifest first: what a run resumed on one process does once its
    ``checkpoint.npz`` is written, so that the pieces (of an earlier step) are not read."""
    run_dir = Path(run_dir)
    if (run_dir / MANIFEST).exists() and remove_output(run_dir / MANIFEST):
        for piece in sorted((run_dir / PIECES_DIR).glob("*/*.npz")):
            remove_output(piece)


def _piece_name(rank: int) -> str:
    return f"rank{rank:04d}.npz"


def _prepare_slot(run_dir: Path, size: int) -> str:
    """Rank 0: the slot the manifest does not name, its folder made, and every name the
    checkpoint of ``size`` ranks writes there recorded; returns the slot."""
    try:
        current = json.loads((run_dir / MANIFEST).read_text(encoding="utf-8")).get("slot")
    except (OSError, ValueError, AttributeError):
        current = None
    slot = SLOTS[1] if current == SLOTS[0] else SLOTS[0]
    folder = run_dir / PIECES_DIR / slot
    for directory in (folder.parent, folder):
        record_output(directory, directory=True)
        directory.mkdir(exist_ok=True)
    for name in (_NODES_PIECE, *(_piece_name(r) for r in range(size))):
        record_output(folder / name)
    record_output(run_dir / MANIFEST)
    return slot


def write_manifest(path, manifest: dict) -> Path:
    """The manifest ``checkpoint.json`` of a distributed checkpoint, atomically: the step that
    makes the pieces it names the checkpoint."""
    with atomic_write(path, "w", encoding="utf-8") as handle:
        json.dump(manifest, handle, indent=1)
    return Path(path)


def find_checkpoint(run_dir) -> Path | None:
    """The checkpoint of the run directory ``run_dir`` that a resume reads: ``checkpoint.npz``
    or the manifest ``checkpoint.json``; where both are there (a run that changed between one
    process and several ranks, killed before the older one was removed), the one of the later
    step; None where there is neither."""
    run_dir = Path(run_dir)
    found = [p for p in (run_dir / CHECKPOINT, run_dir / MANIFEST) if p.is_file()]
    if len(found) < 2:
        return found[0] if found else None
    steps = [_step_of(p) for p in found]
    if steps[1] is not None and (steps[0] is None or steps[1] > steps[0]):
        return found[1]
    return found[0]


def _step_of(path: Path) -> int | None:
    """The step of the checkpoint ``path`` from its metadata alone; None where it is unreadable."""
    try:
        if path.suffix == ".json":
            return int(json.loads(path.read_text(encoding="utf-8"))["step"])
        with np.load(path, allow_pickle=False) as npz:
            return int(json.loads(str(npz[_META]))["step"])
    except Exception:  # noqa: BLE001 (any fault of the file: the other one is read)
        return None


def _load_pieces(path: Path):
    """The checkpoint of the manifest ``path``: the nodes and scalars of its nodes file and the
    whole body, each piece's points put at their global ids."""
    pieces, nodes_path, time, step, n = _manifest(path)
    nodes, extra = _read_nodes(path, nodes_path, time, step)
    fields, internal, seen = {}, {}, np.zeros(n, dtype=np.int64)
    for file in pieces:
        ids, arrays = _read_piece(path, file, time, step, n, fields, internal)
        for whole, part in zip((fields, internal), arrays):
            for name, a in part.items():
                if name not in whole:
                    whole[name] = np.empty((n,) + a.shape[1:], dtype=a.dtype)
                whole[name][ids] = a
        np.add.at(seen, ids, 1)
    _check_each_point_once(path, seen)
    return nodes, _material_points(path, fields, internal), time, step, extra


@dataclasses.dataclass
class PointShare:
    """A rank's share of the material points of a distributed checkpoint
    (:func:`load_checkpoint_share`): the ``material_points`` of the pieces it read, in the
    order of their global ``ids`` (sorted), of a body of ``n_points``."""

    ids: np.ndarray
    material_points: MaterialPoints
    n_points: int


def load_checkpoint_share(path, ranks):
    """The checkpoint of the manifest ``path`` (a distributed run's, ``checkpoint.json``) read
    by ``ranks`` (a :class:`pyotm.distributed.Ranks`) in shares: returns ``(nodes, share, time,
    step, extra)``, with this rank's :class:`PointShare`. Every rank reads the nodes file and
    the pieces ``rank, rank + R, ...`` of R ranks, none of the others, so that the body is
    read once over the ranks (a rank beyond the pieces gets none). A fault in any piece, or
    pieces that do not hold each point once, raises CheckpointError on every rank."""
    path = Path(path)

    def read():
        pieces, nodes_path, time, step, n = _manifest(path)
        nodes, extra = _read_nodes(path, nodes_path, time, step)
        fields, internal, parts = {}, {}, []
        for file in pieces[ranks.rank::ranks.size]:
            parts.append(_read_piece(path, file, time, step, n, fields, internal))
            for whole, arrays in zip((fields, internal), parts[-1][1]):
                for name, a in arrays.items():
                    whole.setdefault(name, a)
        return nodes, extra, time, step, n, parts

    nodes, extra, time, step, n, parts = on_ranks(ranks, read)
    # the arrays every rank's pieces hold, the same names, shapes and types on each
    layout = _layout(parts)
    layouts = [found for found in ranks.allgather(layout) if found is not None]
    if any(found != layouts[0] for found in layouts):
        raise CheckpointError(f"the pieces of '{path}' do not hold the same arrays: "
                              f"{layouts[0]} and {next(f for f in layouts if f != layouts[0])}")
    ids = np.concatenate([np.zeros(0, dtype=np.int64), *(ids for ids, _ in parts)])
    every_id = np.concatenate(ranks.allgather(ids))
    _check_each_point_once(path, np.bincount(every_id, minlength=n))
    order = np.argsort(ids, kind="stable")
    in_order = bool(np.all(order == np.arange(len(ids))))

    def joined(k, name, shape, dtype):
        """Array ``name`` of the rank's pieces in the order of their ids (one piece in order,
        the usual resume on the ranks that wrote it, as read: no copy)."""
        arrays = [part[k][name] for _, part in parts]
        if len(arrays) == 1 and in_order:
            return arrays[0]
        return np.concatenate([np.empty((0, *shape), dtype=dtype), *arrays])[order]

    whole = [{name: joined(k, name, shape, dtype) for name, (shape, dtype) in names.items()}
             for k, names in enumerate(layouts[0] if layouts else ({}, {}))]
    share = PointShare(ids=ids[order], material_points=_material_points(path, *whole),
                       n_points=n)
    return nodes, share, time, step, extra


def _layout(parts) -> tuple[dict, dict] | None:
    """The names, trailing shapes and dtypes of the arrays of ``parts`` (None: no pieces)."""
    if not parts:
        return None
    _, (fields, internal) = parts[0]
    return tuple({name: (a.shape[1:], str(a.dtype)) for name, a in sorted(arrays.items())}
                 for arrays in (fields, internal))


def _manifest(path: Path) -> tuple[list[Path], Path, float, int, int]:
    """The pieces, the nodes file, the time, step and number of points of the manifest
    ``path``."""
    try:
        manifest = json.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise CheckpointError(f"cannot read checkpoint '{path}': {exc.strerror or exc}") from None
    except ValueError as exc:
        raise CheckpointError(f"'{path}' is not a valid pyotm checkpoint: {exc}") from None
    try:
        if not isinstance(manifest, dict) or manifest.get("format") != DISTRIBUTED_FORMAT \
                or manifest.get("version") != DISTRIBUTED_VERSION:
            found = manifest if isinstance(manifest, dict) else {}
            raise ValueError(f"format {found.get('format')!r} version {found.get('version')!r}, "
                             f"expected {DISTRIBUTED_FORMAT!r} version {DISTRIBUTED_VERSION}")
        time, step, n = float(manifest["time"]), int(manifest["step"]), int(manifest["n_points"])
        pieces = [path.parent / name for name in manifest["pieces"]]
        if len(pieces) != int(manifest["ranks"]):
            raise ValueError(f"it names {len(pieces)} pieces for {manifest['ranks']} ranks")
        nodes = path.parent / manifest["nodes"]
    except (KeyError, TypeError, ValueError) as exc:
        raise CheckpointError(f"'{path}' is not a valid pyotm checkpoint: {exc!r}") from None
    return pieces, nodes, time, step, n


def _part(path: Path, file: Path, time: float, step: int) -> tuple[dict, dict]:
    """The arrays and metadata of ``file``, a piece (or the nodes file) of the checkpoint of the
    manifest ``path`` at ``time`` after ``step`` steps."""
    data, meta = _read(file)
    if meta.get("format") != PIECE_FORMAT or meta.get("version") != DISTRIBUTED_VERSION \
            or meta.get("step") != step or meta.get("time") != time:
        raise CheckpointError(f"'{file}' is not a piece of the checkpoint of '{path}' (step "
                              f"{step}, t = {time!r} s): it holds format "
                              f"{meta.get('format')!r}, step {meta.get('step')!r}, t = "
                              f"{meta.get('time')!r} s")
    return data, meta


def _read_nodes(path: Path, nodes_path: Path, time: float, step: int) -> tuple[Nodes, dict]:
    """The nodes and the scalars (``extra``) of the nodes file of the manifest ``path``."""
    data, meta = _part(path, nodes_path, time, step)
    try:
        nodes = Nodes(**_take(data, _NODES))
        extra = {**_take(data, _EXTRA), **meta["extra"]}
        if data:
            raise ValueError(f"unknown arrays {sorted(data)}")
    except (KeyError, TypeError, ValueError) as exc:
        raise CheckpointError(f"'{nodes_path}' is not a valid pyotm checkpoint: {exc!r}") from exc
    return nodes, extra


def _read_piece(path: Path, file: Path, time: float, step: int, n: int, fields: dict,
                internal: dict) -> tuple[np.ndarray, tuple[dict, dict]]:
    """The global ids and the arrays (fields, internal) of the piece ``file`` of a body of
    ``n`` points, checked against the arrays ``fields`` and ``internal`` of the pieces read
    before it (name -> an array of each; empty for the first)."""
    data, _ = _part(path, file, time, step)
    try:
        ids = data.pop(_GLOBAL_IDS)
        if ids.ndim != 1 or (len(ids) and (ids.min() < 0 or ids.max() >= n)):
            raise ValueError(f"its global ids are not indices of the {n} points")
        arrays = _take(data, _MP), _take(data, _INTERNAL)
        for before, found in zip((fields, internal), arrays):
            if before and found.keys() != before.keys():
                raise ValueError(f"it holds the arrays {sorted(found)}, the first piece "
                                 f"{sorted(before)}")
            for name, a in found.items():
                like = before.get(name, a)
                if a.shape[:1] != ids.shape or a.shape[1:] != like.shape[1:] \
                        or a.dtype != like.dtype:
                    raise ValueError(f"its array {name!r} has shape {a.shape} and dtype "
                                     f"{a.dtype} for {len(ids)} points")
        if data:
            raise ValueError(f"unknown arrays {sorted(data)}")
    except (KeyError, TypeError, ValueError) as exc:
        raise CheckpointError(f"'{file}' is not a valid pyotm checkpoint: {exc!r}") from exc
    return ids, arrays


def _check_each_point_once(path: Path, seen: np.ndarray) -> None:
    if not np.all(seen == 1):
        raise CheckpointError(f"the pieces of '{path}' do not hold each of its {len(seen)} "
                              f"material points once")


def _material_points(path: Path, fields: dict, internal: dict) -> MaterialPoints:
    try:
        return MaterialPoints(**fields, internal=internal)
    except TypeError as exc:
        raise CheckpointError(f"'{path}' is not a valid pyotm checkpoint: {exc!r}") from exc


#: the solver's arrays that version 1 kept in ``extra``, and the dataclass that holds each now
_VERSION_1_ARRAYS = {"discarded": "material_points", "stretch_min": "material_points",
                     "stretch_max": "material_points", "lam0": "material_points",
                     "force_external": "nodes", "displacement_previous": "nodes"}


def _from_version_1(nodes: Nodes, material_points: MaterialPoints, extra: dict) -> None:
    """Move the solver's arrays of a version-1 ``extra`` into the dataclasses, in place.
    Version 1 did not store the reference spacing: ``extra["checkpoint_version"] = 1`` tells
    ``Simulation.restore`` to take its problem's (``MaterialPoints.spacing0`` is otherwise the
    current spacing here)."""
    owners = {"nodes": nodes, "material_points": material_points}
    for name, owner in _VERSION_1_ARRAYS.items():
        value = extra.pop(name, None)
        if value is not None:
            setattr(owners[owner], name, np.ascontiguousarray(value))
    extra["checkpoint_version"] = 1


def _take(data: dict, prefix: str) -> dict:
    """Remove and return the entries of ``data`` under ``prefix``, without the prefix."""
    names = [k for k in data if k.startswith(prefix)]
    return {k[len(prefix):]: data.pop(k) for k in names}
