"""Reading and writing one episode file (HDF5, ``ardemo.episode/1``; layout in DESIGN.md).

Final episode files are written whole, to a hidden temporary name beside the target, fsynced and
then ``os.replace``d onto the final name, so a half-written final file is never visible. They use
HDF5's default (oldest) file format so that any HDF5 >= 1.8 tool can read them.

The reader validates everything the contract promises (schema attribute, required datasets,
dtypes, shapes, strictly increasing time) and turns every failure into one
:class:`~ardemo.errors.DatasetError` sentence that names the file.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from ardemo.errors import DatasetError

from .schema import (
    HAND_WIDTH,
    N_ARM_JOINTS,
    SAMPLE_ARRAYS,
    SCENE_SHAPES,
    SCHEMA,
    SOURCES,
    VERDICTS,
    Episode,
    EpisodeMeta,
)

TMP_SUFFIX = ".tmp"

_OPTIONAL_ARRAYS: dict[str, tuple[str, np.dtype]] = {
    # Episode attribute -> (HDF5 path, dtype)
    "hand": ("hand", np.dtype(np.float32)),
    "keys": ("keys", np.dtype(np.int64)),
    "key_kind": ("key_kind", np.dtype(np.uint8)),
    "truth_ee_pos": ("truth/ee_pos", np.dtype(np.float64)),
    "truth_event_time": ("truth/event_time", np.dtype(np.float64)),
    "truth_event_kind": ("truth/event_kind", np.dtype(np.uint8)),
}


# ----------------------------------------------------------------------------- metadata codec


def meta_to_attrs(meta: EpisodeMeta) -> dict[str, Any]:
    """The root attributes of an episode file for ``meta`` (JSON where the schema says JSON)."""
    attrs: dict[str, Any] = {
        "schema": SCHEMA,
        "id": meta.id,
        "task": meta.task,
        "robot": meta.robot,
        "joint_names": json.dumps(list(meta.joint_names)),
        "source": meta.source,
        "device": meta.device,
        "operator": meta.operator,
        "created": meta.created,
        "calibration": json.dumps(np.asarray(meta.calibration, dtype=np.float64).tolist()),
        "fixed_joints": json.dumps({str(k): float(v) for k, v in meta.fixed_joints.items()}),
        "complete": np.bool_(meta.complete),
        "parent": meta.parent or "",
    }
    if meta.processing is not None:
        attrs["processing"] = json.dumps(meta.processing, default=_json_default)
    if meta.verdict is not None:
        attrs["verdict"] = meta.verdict
        attrs["verdict_reason"] = meta.verdict_reason
        attrs["verdict_by"] = meta.verdict_by
        attrs["verdict_at"] = meta.verdict_at
    if meta.generation is not None:
        attrs["generation"] = json.dumps(meta.generation, default=_json_default)
    return attrs


def meta_to_json(meta: EpisodeMeta) -> dict[str, Any]:
    """``meta`` as plain JSON values (used by the journal)."""
    return {
        "id": meta.id,
        "task": meta.task,
        "robot": meta.robot,
        "joint_names": list(meta.joint_names),
        "source": meta.source,
        "device": meta.device,
        "operator": meta.operator,
        "created": meta.created,
        "calibration": np.asarray(meta.calibration, dtype=np.float64).tolist(),
        "fixed_joints": {str(k): float(v) for k, v in meta.fixed_joints.items()},
        "complete": bool(meta.complete),
        "processing": json.loads(json.dumps(meta.processing, default=_json_default)),
        "parent": meta.parent,
        "verdict": meta.verdict,
        "verdict_reason": meta.verdict_reason,
        "verdict_by": meta.verdict_by,
        "verdict_at": meta.verdict_at,
        "generation": json.loads(json.dumps(meta.generation, default=_json_default)),
    }


def meta_from_json(d: dict[str, Any]) -> EpisodeMeta:
    """Inverse of :func:`meta_to_json`."""
    return EpisodeMeta(
        id=d["id"],
        task=d["task"],
        robot=d["robot"],
        joint_names=list(d["joint_names"]),
        source=d["source"],
        device=d["device"],
        operator=d["operator"],
        created=d["created"],
        calibration=np.asarray(d["calibration"], dtype=np.float64),
        fixed_joints=dict(d["fixed_joints"]),
        complete=bool(d["complete"]),
        processing=d["processing"],
        parent=d["parent"],
        # journals written before verdicts existed have none of these keys
        verdict=d.get("verdict"),
        verdict_reason=d.get("verdict_reason", ""),
        verdict_by=d.get("verdict_by", ""),
        verdict_at=d.get("verdict_at", ""),
        generation=d.get("generation"),
    )


def _json_default(o: Any) -> Any:
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(f"{type(o).__name__} is not JSON serialisable")


def check_meta(meta: EpisodeMeta, where: str) -> None:
    """Raise DatasetError if ``meta`` cannot be stored (bad id, unknown source, bad calibration)."""
    if not isinstance(meta.id, str) or not is_safe_id(meta.id):
        raise DatasetError(
            f"{where}: episode id {meta.id!r} is not usable as a file name "
            "(use letters, digits, '-', '_' and '.', not starting with '.')"
        )
    if not meta.task:
        raise DatasetError(f"{where}: episode {meta.id} has no task")
    if meta.source not in SOURCES:
        raise DatasetError(
            f"{where}: episode {meta.id} has source {meta.source!r}; expected one of {', '.join(SOURCES)}"
        )
    if np.shape(meta.calibration) != (4, 4):
        raise DatasetError(f"{where}: episode {meta.id} calibration must be 4x4, got shape {np.shape(meta.calibration)}")
    if meta.joint_names and len(meta.joint_names) != N_ARM_JOINTS:
        raise DatasetError(
            f"{where}: episode {meta.id} has {len(meta.joint_names)} joint_names; /joints has {N_ARM_JOINTS} columns"
        )
    if meta.verdict not in (None, *VERDICTS):
        raise DatasetError(
            f"{where}: episode {meta.id} has verdict {meta.verdict!r}; expected one of {', '.join(VERDICTS)} or none"
        )
    try:
        json.dumps(meta.processing, default=_json_default)
        json.dumps(meta.generation, default=_json_default)
        {str(k): float(v) for k, v in meta.fixed_joints.items()}
    except (TypeError, ValueError) as e:
        raise DatasetError(f"{where}: episode {meta.id} processing/fixed_joints are not JSON values ({e})") from None


def is_safe_id(episode_id: str) -> bool:
    """Whether ``episode_id`` can be a file stem in ``episodes/`` (no separators, not hidden)."""
    return (
        0 < len(episode_id) <= 200
        and not episode_id.startswith(".")
        and all(c.isalnum() or c in "-_." for c in episode_id)
        and episode_id.isascii()
    )


# ----------------------------------------------------------------------------- validation


def check_episode(ep: Episode, where: str) -> Episode:
    """A copy of ``ep`` with every array in its schema dtype, or DatasetError saying what is wrong.

    Casting is only done where it cannot change a value's meaning (e.g. float32 -> float64, a
    0/1 int array -> uint8); a gripper of 0.7 or a non-increasing time raises instead.
    """
    check_meta(ep.meta, where)
    n = int(np.shape(ep.time)[0]) if np.ndim(ep.time) >= 1 else -1
    if n < 0:
        raise DatasetError(f"{where}: /time must be a 1-D array")
    out: dict[str, Any] = {}
    for name, (dtype, shape) in SAMPLE_ARRAYS.items():
        a = np.asarray(getattr(ep, name))
        if a.shape != (n, *shape):
            raise DatasetError(f"{where}: /{name} has shape {a.shape}; expected {(n, *shape)}")
        out[name] = _cast(a, dtype, f"{where}: /{name}")
    if n > 1 and not np.all(np.diff(out["time"]) > 0):
        raise DatasetError(f"{where}: /time is not strictly increasing")
    if not np.all(np.isfinite(out["time"])):
        raise DatasetError(f"{where}: /time has non-finite values")
    if np.any(out["gripper"] > 1):
        raise DatasetError(f"{where}: /gripper must be 0 (open) or 1 (closed)")
    opt: dict[str, Any] = {}
    for attr, (hpath, dtype) in _OPTIONAL_ARRAYS.items():
        v = getattr(ep, attr)
        opt[attr] = None if v is None else _cast(np.asarray(v), dtype, f"{where}: /{hpath}")
    if opt["hand"] is not None and (opt["hand"].ndim != 3 or opt["hand"].shape[0] != n or opt["hand"].shape[2] != HAND_WIDTH):
        raise DatasetError(f"{where}: /hand has shape {opt['hand'].shape}; expected ({n}, J, {HAND_WIDTH})")
    for attr in ("keys", "key_kind", "truth_event_time", "truth_event_kind"):
        if opt[attr] is not None and opt[attr].ndim != 1:
            raise DatasetError(f"{where}: /{_OPTIONAL_ARRAYS[attr][0]} must be 1-D, got shape {opt[attr].shape}")
    if opt["keys"] is not None and opt["keys"].size and (opt["keys"].min() < 0 or opt["keys"].max() >= n):
        raise DatasetError(f"{where}: /keys has indices outside 0..{n - 1}")
    if opt["key_kind"] is not None and (opt["keys"] is None or opt["key_kind"].shape != opt["keys"].shape):
        raise DatasetError(f"{where}: /key_kind must accompany /keys with the same length")
    if opt["truth_ee_pos"] is not None and opt["truth_ee_pos"].shape != (n, 3):
        raise DatasetError(f"{where}: /truth/ee_pos has shape {opt['truth_ee_pos'].shape}; expected {(n, 3)}")
    te, tk = opt["truth_event_time"], opt["truth_event_kind"]
    if (te is None) != (tk is None) or (te is not None and te.shape != tk.shape):
        raise DatasetError(f"{where}: /truth/event_time and /truth/event_kind must be given together with the same length")
    scene = check_scene(ep.scene, where)
    meta = EpisodeMeta(**{**ep.meta.__dict__})
    meta.calibration = np.asarray(meta.calibration, dtype=np.float64)
    return Episode(meta=meta, scene=scene, **out, **opt)


def check_scene(scene: dict[str, Any], where: str) -> dict[str, np.ndarray]:
    """``scene`` as float64 arrays of the shapes in SCENE_SHAPES, or DatasetError."""
    out = {}
    for k, v in scene.items():
        if k not in SCENE_SHAPES:
            raise DatasetError(f"{where}: unknown scene entry {k!r}; expected one of {', '.join(SCENE_SHAPES)}")
        a = _cast(np.asarray(v), np.dtype(np.float64), f"{where}: /scene/{k}")
        want = SCENE_SHAPES[k]
        if a.ndim != len(want) or any(w not in (-1, s) for w, s in zip(want, a.shape, strict=True)):
            raise DatasetError(f"{where}: /scene/{k} has shape {a.shape}; expected {want} (-1 = any)")
        out[k] = a
    return out


def _cast(a: np.ndarray, dtype: np.dtype, what: str) -> np.ndarray:
    """``a`` as ``dtype``; integer and bool targets accept only values they hold exactly."""
    if a.dtype == dtype:
        return np.ascontiguousarray(a)
    if a.dtype.kind not in "biuf":
        raise DatasetError(f"{what} has dtype {a.dtype}; expected {dtype}")
    if dtype.kind == "f":
        return a.astype(dtype)
    with np.errstate(invalid="ignore", over="ignore"):
        c = a.astype(dtype)
        exact = np.array_equal(c.astype(np.float64), a.astype(np.float64))
    if not exact:
        raise DatasetError(f"{what} has values that are not exact {dtype} values")
    return c


# ----------------------------------------------------------------------------- writing


def write_episode_file(path: str | os.PathLike[str], ep: Episode) -> None:
    """Write ``ep`` to ``path`` atomically: temp file beside it, fsync, ``os.replace``, fsync dir.

    Raises DatasetError if ``ep`` breaks the schema; an existing file at ``path`` is replaced.
    """
    path = Path(path)
    write_checked_episode_file(path, check_episode(ep, str(path)))


def write_checked_episode_file(path: Path, ep: Episode) -> None:
    """:func:`write_episode_file` for an episode that already went through :func:`check_episode`."""
    tmp = tmp_path_for(path)
    try:
        with h5py.File(tmp, "w") as f:
            _write_open(f, ep)
        fsync_path(tmp)
        os.replace(tmp, path)
    except OSError as e:
        raise DatasetError(f"could not write {path}: {e.strerror or e}") from None
    finally:
        if tmp.exists():
            tmp.unlink(missing_ok=True)
    fsync_dir(path.parent)


VERDICT_ATTRS = ("verdict", "verdict_reason", "verdict_by", "verdict_at")
"""The root attributes of a review verdict (absent while unreviewed)."""


def rewrite_root_attrs(path: Path, meta: EpisodeMeta, names: tuple[str, ...], extra: dict[str, Any] | None = None) -> None:
    """Set the root attributes ``names`` of the episode file ``path`` from ``meta`` (removing those
    ``meta`` does not have), crash-safely: a copy is edited, fsynced and renamed over the file, so
    a crash leaves the old or the new file whole. The datasets are copied byte for byte.

    ``extra``: further root attributes to set, name -> value (e.g. the review room's ``quality``
    JSON); they are added to ``names``."""
    attrs = meta_to_attrs(meta)
    if extra:
        attrs.update(extra)
        names = (*names, *extra)
    tmp = tmp_path_for(path)
    try:
        shutil.copyfile(path, tmp)
        with h5py.File(tmp, "r+") as f:
            for k in names:
                if k in f.attrs:
                    del f.attrs[k]
                if k in attrs:
                    f.attrs[k] = attrs[k]
        fsync_path(tmp)
        os.replace(tmp, path)
    except OSError as e:
        raise DatasetError(f"could not rewrite the attributes of {path}: {e.strerror or e}") from None
    finally:
        tmp.unlink(missing_ok=True)
    fsync_dir(path.parent)


def tmp_path_for(path: Path) -> Path:
    """The hidden temporary name used while writing ``path``: ``.<name>.<pid>.<n>.tmp``.

    The pid lets recover() tell an abandoned temporary file from one another process is writing.
    """
    return path.parent / f".{path.name}.{os.getpid()}.{os.urandom(3).hex()}{TMP_SUFFIX}"


def _write_open(f: h5py.File, ep: Episode) -> None:
    for name in SAMPLE_ARRAYS:
        f.create_dataset(name, data=getattr(ep, name))
    for attr, (hpath, _) in _OPTIONAL_ARRAYS.items():
        v = getattr(ep, attr)
        if v is not None:
            f.create_dataset(hpath, data=v)
    for k, v in ep.scene.items():
        f.create_dataset(f"scene/{k}", data=v)
    for k, v in meta_to_attrs(ep.meta).items():
        f.attrs[k] = v


def fsync_path(path: Path) -> None:
    """fsync a file by path (after h5py closed it)."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def fsync_dir(path: Path) -> None:
    """fsync a directory so that a rename or unlink in it is durable."""
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


# ----------------------------------------------------------------------------- reading


def read_episode(path: str | os.PathLike[str]) -> Episode:
    """Read and validate one episode file. DatasetError for missing, corrupt, truncated, not-ardemo
    or wrong-schema files, naming the file and the problem."""
    path = Path(path)
    with _open(path) as f:
        return _guard(path, lambda: _read_open(f, path, data=True))  # type: ignore[return-value]


def read_episode_header(path: str | os.PathLike[str]) -> tuple[EpisodeMeta, int, float]:
    """(meta, n_samples, duration_s) of an episode file, validating its structure but reading only
    ``/time`` of the data (cheap enough to rebuild a catalog from many files)."""
    path = Path(path)
    with _open(path) as f:
        return _guard(path, lambda: _read_open(f, path, data=False))  # type: ignore[return-value]


def _open(path: Path) -> h5py.File:
    if not path.exists():
        raise DatasetError(f"{path} does not exist")
    if not path.is_file():
        raise DatasetError(f"{path} is not a file")
    try:
        return h5py.File(path, "r")
    except Exception:  # h5py raises OSError/others with HDF5 stack text; one sentence instead
        raise DatasetError(f"{path} is truncated or not an HDF5 file") from None


def _guard(path: Path, fn: Any) -> Any:
    try:
        return fn()
    except DatasetError:
        raise
    except Exception as e:  # any low-level read failure inside an opened file
        first = str(e).splitlines()[0] if str(e) else ""
        raise DatasetError(f"{path} is truncated or corrupt ({type(e).__name__}: {first})") from None


def _attr_str(f: h5py.File, path: Path, name: str, default: str | None = None) -> str:
    if name not in f.attrs:
        if default is None:
            raise DatasetError(f"{path} is missing the root attribute {name!r}")
        return default
    v = f.attrs[name]
    if isinstance(v, bytes):
        v = v.decode("utf-8")
    if isinstance(v, np.ndarray) and v.shape == ():
        v = v.item()
    if not isinstance(v, str):
        raise DatasetError(f"{path}: root attribute {name!r} is not a string")
    return v


def _attr_json(f: h5py.File, path: Path, name: str, default: str | None = None) -> Any:
    s = _attr_str(f, path, name, default)
    try:
        return json.loads(s)
    except json.JSONDecodeError:
        raise DatasetError(f"{path}: root attribute {name!r} is not valid JSON") from None


def _read_meta(f: h5py.File, path: Path) -> EpisodeMeta:
    if "schema" not in f.attrs:
        raise DatasetError(f"{path} is not an ardemo episode (no 'schema' attribute)")
    schema = _attr_str(f, path, "schema")
    if schema != SCHEMA:
        raise DatasetError(f"{path} has schema {schema!r}; this ardemo reads {SCHEMA!r}")
    if "complete" not in f.attrs:
        raise DatasetError(f"{path} is missing the root attribute 'complete'")
    calibration = np.asarray(_attr_json(f, path, "calibration"), dtype=np.float64)
    if calibration.shape != (4, 4):
        raise DatasetError(f"{path}: attribute 'calibration' is not a 4x4 matrix")
    joint_names = _attr_json(f, path, "joint_names")
    if not isinstance(joint_names, list) or not all(isinstance(j, str) for j in joint_names):
        raise DatasetError(f"{path}: attribute 'joint_names' is not a JSON list of names")
    fixed = _attr_json(f, path, "fixed_joints", "{}")
    if not isinstance(fixed, dict):
        raise DatasetError(f"{path}: attribute 'fixed_joints' is not a JSON object")
    processing = _attr_json(f, path, "processing") if "processing" in f.attrs else None
    generation = _attr_json(f, path, "generation") if "generation" in f.attrs else None
    verdict = _attr_str(f, path, "verdict", "") or None
    if verdict not in (None, *VERDICTS):
        raise DatasetError(f"{path}: attribute 'verdict' is {verdict!r}; expected one of {', '.join(VERDICTS)}")
    return EpisodeMeta(
        id=_attr_str(f, path, "id"),
        task=_attr_str(f, path, "task"),
        robot=_attr_str(f, path, "robot"),
        joint_names=joint_names,
        source=_attr_str(f, path, "source"),
        device=_attr_str(f, path, "device", ""),
        operator=_attr_str(f, path, "operator", ""),
        created=_attr_str(f, path, "created"),
        calibration=calibration,
        fixed_joints={str(k): float(v) for k, v in fixed.items()},
        complete=bool(f.attrs["complete"]),
        processing=processing,
        parent=_attr_str(f, path, "parent", "") or None,
        verdict=verdict,
        verdict_reason=_attr_str(f, path, "verdict_reason", "") if verdict else "",
        verdict_by=_attr_str(f, path, "verdict_by", "") if verdict else "",
        verdict_at=_attr_str(f, path, "verdict_at", "") if verdict else "",
        generation=generation,
    )


def _dataset(f: h5py.File, path: Path, hpath: str, dtype: np.dtype, shape: tuple[int, ...] | None) -> h5py.Dataset:
    obj = f.get(hpath)
    if not isinstance(obj, h5py.Dataset):
        raise DatasetError(f"{path} is missing the required dataset /{hpath}")
    if obj.dtype != dtype:
        raise DatasetError(f"{path}: /{hpath} has dtype {obj.dtype}; expected {dtype}")
    if shape is not None and (
        len(obj.shape) != len(shape) or any(w not in (-1, s) for w, s in zip(shape, obj.shape, strict=True))
    ):
        want = tuple("N" if w == -1 else w for w in shape)
        raise DatasetError(f"{path}: /{hpath} has shape {obj.shape}; expected {want}")
    return obj


def _read_open(f: h5py.File, path: Path, data: bool) -> Episode | tuple[EpisodeMeta, int, float]:
    meta = _read_meta(f, path)
    tds = _dataset(f, path, "time", SAMPLE_ARRAYS["time"][0], (-1,))
    n = tds.shape[0]
    dsets = {name: _dataset(f, path, name, dtype, (n, *shape)) for name, (dtype, shape) in SAMPLE_ARRAYS.items()}
    if meta.joint_names and len(meta.joint_names) != N_ARM_JOINTS:
        raise DatasetError(
            f"{path}: attribute 'joint_names' has {len(meta.joint_names)} names; /joints has {N_ARM_JOINTS} columns"
        )
    opt_shapes: dict[str, tuple[int, ...]] = {
        "hand": (n, -1, HAND_WIDTH),
        "keys": (-1,),
        "key_kind": (-1,),
        "truth_ee_pos": (n, 3),
        "truth_event_time": (-1,),
        "truth_event_kind": (-1,),
    }
    opt = {
        attr: _dataset(f, path, hpath, dtype, opt_shapes[attr]) if hpath in f else None
        for attr, (hpath, dtype) in _OPTIONAL_ARRAYS.items()
    }
    if opt["key_kind"] is not None and (opt["keys"] is None or opt["key_kind"].shape != opt["keys"].shape):
        raise DatasetError(f"{path}: /key_kind does not match /keys")
    te, tk = opt["truth_event_time"], opt["truth_event_kind"]
    if (te is None) != (tk is None) or (te is not None and tk is not None and te.shape != tk.shape):
        raise DatasetError(f"{path}: /truth/event_time and /truth/event_kind do not match")
    scene_ds = {}
    if "scene" in f:
        grp = f["scene"]
        if not isinstance(grp, h5py.Group):
            raise DatasetError(f"{path}: /scene is not a group")
        for k in grp:
            scene_ds[k] = _dataset(f, path, f"scene/{k}", np.dtype(np.float64), SCENE_SHAPES.get(k))
    time = tds[()]
    if n > 1 and not np.all(np.diff(time) > 0):
        raise DatasetError(f"{path}: /time is not strictly increasing")
    duration = float(time[-1] - time[0]) if n > 1 else 0.0
    if not data:
        return meta, n, duration
    arrays = {name: (time if name == "time" else ds[()]) for name, ds in dsets.items()}
    return Episode(
        meta=meta,
        **arrays,
        **{attr: (None if ds is None else ds[()]) for attr, ds in opt.items()},
        scene={k: ds[()] for k, ds in scene_ds.items()},
    )
