"""Demonstration datasets written by ``ocirl collect``, read as numpy arrays.

A dataset is a directory with ``manifest.json`` and ``data.safetensors`` (format versions 1 to
3; see ``agents/src/dataset/mod.rs``). This reader checks what the Rust reader checks
that matters for using the arrays: the manifest's format, the data file's size and SHA-256, every
tensor's dtype and shape. Arrays are read-only views of one memory map of the file (nothing is
copied until you do).
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ocirl._ocirl import OcirlError

FORMAT = "ocirl-dataset"
VERSIONS = (1, 2, 3)
# The control period of a manifest older than version 3 (which records it): the default 20 Hz.
DEFAULT_CONTROL_DT = 0.05
DTYPES = {"F32": np.float32, "U8": np.uint8, "U32": np.uint32}


class DatasetError(OcirlError):
    """A dataset that cannot be read, naming the file and what is wrong."""


@dataclass(frozen=True)
class Dataset:
    """N transitions as columns (row i of each array is transition i).

    ``actions`` is the expert's label (what behaviour cloning imitates), ``applied_actions`` the
    action the env was stepped with (from which ``rewards`` and ``next_obs`` came; equal to
    ``actions`` in a version-1 dataset). ``raster`` / ``next_raster`` are ``(N, C, H, W)``
    ``uint8`` or None.
    """

    obs: np.ndarray
    actions: np.ndarray
    applied_actions: np.ndarray
    rewards: np.ndarray
    reward_terms: dict[str, np.ndarray]
    next_obs: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    episode: np.ndarray
    raster: np.ndarray | None
    next_raster: np.ndarray | None
    manifest: dict = field(repr=False)

    def __len__(self) -> int:
        return len(self.rewards)

    @property
    def control_dt(self) -> float:
        """The control period the actions were held for, s (``world.control_dt``)."""
        return float(self.manifest.get("control_dt", DEFAULT_CONTROL_DT))


def _fail(path: Path, message: str):
    raise DatasetError(f"{path}: {message}")


def _read_manifest(directory: Path) -> dict:
    path = directory / "manifest.json"
    if not path.exists():
        if (directory / "data.safetensors").exists():
            _fail(path, "missing while data.safetensors exists: an interrupted write; collect again")
        _fail(directory, "not a dataset directory (no manifest.json)")
    try:
        manifest = json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as e:
        _fail(path, f"line {e.lineno} column {e.colno}: {e.msg}")
    if not isinstance(manifest, dict) or manifest.get("format") != FORMAT:
        _fail(path, f"not an ocirl dataset manifest (format must be {FORMAT!r})")
    if manifest.get("format_version") not in VERSIONS:
        _fail(
            path,
            f"format_version {manifest.get('format_version')!r} is not one this reader knows "
            f"({', '.join(map(str, VERSIONS))})",
        )
    return manifest


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def load_dataset(directory: str | os.PathLike, verify: bool = True) -> Dataset:
    """Reads a dataset directory. ``verify`` checks the data file's SHA-256 against the
    manifest (reads the whole file once). Every problem is a :class:`DatasetError` naming the
    file."""
    directory = Path(directory)
    try:
        return _load(directory, verify)
    except (KeyError, TypeError, ValueError, IndexError) as e:
        if isinstance(e, DatasetError):
            raise
        raise DatasetError(f"{directory}: malformed dataset ({type(e).__name__}: {e})") from None


def _check_values(data: Path, ds: Dataset) -> None:
    """What the Rust reader checks of the values (agents/src/dataset/io.rs)."""
    for name in ("obs", "next_obs", "rewards", "actions", "applied_actions"):
        if not np.isfinite(getattr(ds, name)).all():
            _fail(data, f"tensor `{name}` holds a NaN or infinite value")
    for name in ("actions", "applied_actions"):
        if (np.abs(getattr(ds, name)) > 1.0).any():
            _fail(data, f"tensor `{name}` holds a value outside [-1, 1]")
    for name, terms in ds.reward_terms.items():
        if not np.isfinite(terms).all():
            _fail(data, f"tensor `reward_terms.{name}` holds a NaN or infinite value")
    episodes = int(ds.manifest["episodes"])
    if len(ds.episode) and (int(ds.episode.max()) >= episodes):
        _fail(data, f"tensor `episode` numbers an episode beyond the manifest's {episodes}")
    first_seen = np.unique(ds.episode, return_index=True)[1]
    if not (np.diff(ds.episode[np.sort(first_seen)].astype(np.int64)) == 1).all():
        _fail(data, "tensor `episode` does not number episodes 0..E in order of appearance")


def _load(directory: Path, verify: bool) -> Dataset:
    manifest = _read_manifest(directory)
    if manifest.get("data_file") != "data.safetensors":
        _fail(directory / "manifest.json", f"data_file must be \"data.safetensors\", got {manifest.get('data_file')!r}")
    data = directory / "data.safetensors"
    if not data.exists():
        _fail(data, "missing (the manifest names it)")
    size = data.stat().st_size
    if size != manifest.get("data_bytes"):
        _fail(data, f"has {size} bytes, the manifest says {manifest.get('data_bytes')}: truncated or replaced")
    if verify and _sha256(data) != manifest.get("data_sha256"):
        _fail(data, "SHA-256 differs from the manifest's: the file is corrupt or was modified")
    raw = np.memmap(data, dtype=np.uint8, mode="r")
    if size < 8:
        _fail(data, "too short for a safetensors header")
    header_len = int(np.frombuffer(raw[:8], dtype="<u8")[0])
    if 8 + header_len > size:
        _fail(data, f"header of {header_len} bytes runs past the end of the file")
    try:
        header = json.loads(bytes(raw[8 : 8 + header_len]))
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        _fail(data, f"safetensors header is not JSON: {e}")
    if not isinstance(header, dict):
        _fail(data, "safetensors header is not a JSON object")
    base = 8 + header_len

    def tensor(name: str, dtype: str, shape: tuple[int, ...] | None = None) -> np.ndarray:
        entry = header.get(name)
        if entry is None:
            _fail(data, f"has no tensor `{name}`")
        if entry.get("dtype") != dtype:
            _fail(data, f"tensor `{name}` is {entry.get('dtype')}, expected {dtype}")
        got = tuple(entry.get("shape", ()))
        if shape is not None and got != shape:
            _fail(data, f"tensor `{name}` has shape {list(got)}, expected {list(shape)}")
        start, end = entry["data_offsets"]
        if not 0 <= start <= end:
            _fail(data, f"tensor `{name}` has data_offsets [{start}, {end}]")
        np_dtype = np.dtype(DTYPES[dtype]).newbyteorder("<")
        expected.add(name)
        if end - start != int(np.prod(got)) * np_dtype.itemsize or base + end > size:
            _fail(data, f"tensor `{name}`'s byte range does not fit its shape or the file")
        return np.frombuffer(raw, dtype=np_dtype, count=int(np.prod(got)), offset=base + start).reshape(got)

    expected: set[str] = set()
    n = int(manifest["transitions"])
    d = sum(f["len"] for f in manifest["obs_layout"]["fields"])
    version = manifest["format_version"]
    actions = tensor("actions", "F32", (n, 2))
    raster_shape = manifest.get("raster")
    image = None
    if raster_shape is not None:
        image = (n, raster_shape["channels"], raster_shape["height"], raster_shape["width"])
    ds = Dataset(
        obs=tensor("obs", "F32", (n, d)),
        actions=actions,
        applied_actions=tensor("applied_actions", "F32", (n, 2)) if version >= 2 else actions,
        rewards=tensor("rewards", "F32", (n,)),
        reward_terms={t: tensor(f"reward_terms.{t}", "F32", (n,)) for t in manifest["reward"]["terms"]},
        next_obs=tensor("next_obs", "F32", (n, d)),
        terminated=tensor("terminated", "U8", (n,)).view(np.bool_),
        truncated=tensor("truncated", "U8", (n,)).view(np.bool_),
        episode=tensor("episode", "U32", (n,)),
        raster=tensor("raster", "U8", image) if image else None,
        next_raster=tensor("next_raster", "U8", image) if image else None,
        manifest=manifest,
    )
    extra = sorted(set(header) - expected - {"__metadata__"})
    if extra:
        _fail(data, f"has tensors the format does not define: {', '.join(extra)}")
    flags = {"terminated": ds.terminated, "truncated": ds.truncated}
    for name, flag in flags.items():
        if (flag.view(np.uint8) > 1).any():
            _fail(data, f"tensor `{name}` holds a value other than 0 or 1")
    _check_values(data, ds)
    return ds
