"""Artifacts on disk: atomic writes, manifests and staleness.

Each stage (notebook) writes its files under ``<data_root>/<config>/<stage>/`` and then a
``manifest.json`` naming the config sections and upstream manifests it was produced from
(their hash is the stage's *input hash*), the package version, and each file's SHA-256. A
stage is fresh when its manifest exists, every file matches its hash, and its input hash
equals the one the current config and upstream artifacts give.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import tempfile
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from .errors import ArtifactError
from .lifetime import exit_if_owner_died

DATA_ROOT_ENV = "PREFSTUDY_DATA"
FIGURES_ROOT_ENV = "PREFSTUDY_FIGURES"
# set to "1" by `run --force` for its notebooks: a forced stage reads no cache (the planner's)
FORCE_ENV = "PREFSTUDY_FORCE"


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _atomic_write(path: Path, data: bytes) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as handle:
            handle.write(data)
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp's 0600 would make artifacts private
        exit_if_owner_died(tmp)  # a sweep task's notebook outliving its driver writes nothing (core.lifetime)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` via a temporary file and a rename."""
    _atomic_write(path, data)


def atomic_write_text(path: Path, text: str) -> None:
    _atomic_write(path, text.encode())


def atomic_write_json(path: Path, data: Any) -> None:
    _atomic_write(path, (json.dumps(data, indent=1, sort_keys=True) + "\n").encode())


def atomic_save_npz(path: Path, **arrays: np.ndarray) -> None:
    """Save arrays uncompressed (so they can be memory-mapped), atomically and byte-stable."""
    buffer = io.BytesIO()
    np.savez(buffer, **arrays)
    _atomic_write(path, buffer.getvalue())


def _memory_map_npz(path: Path) -> dict[str, np.ndarray]:
    """Each array of an uncompressed ``.npz`` as a read-only ``np.memmap`` into the file
    (``np.load``'s ``mmap_mode`` maps ``.npy`` files only and reads ``.npz`` members whole)."""
    arrays = {}
    with zipfile.ZipFile(path) as archive, open(path, "rb") as handle:
        for info in archive.infolist():
            if info.compress_type != zipfile.ZIP_STORED or not info.filename.endswith(".npy"):
                raise ValueError(f"member {info.filename} is compressed")
            handle.seek(info.header_offset)
            local = handle.read(30)  # the local file header: its name and extra field lengths at 26 and 28
            start = info.header_offset + 30 + int.from_bytes(local[26:28], "little") + int.from_bytes(local[28:30], "little")
            handle.seek(start)
            version = np.lib.format.read_magic(handle)
            read_header = {(1, 0): np.lib.format.read_array_header_1_0, (2, 0): np.lib.format.read_array_header_2_0}
            if version not in read_header:
                raise ValueError(f"member {info.filename} has .npy format version {version}")
            shape, fortran, dtype = read_header[version](handle)
            if dtype.hasobject:
                raise ValueError(f"member {info.filename} holds Python objects")
            name = info.filename[: -len(".npy")]
            if int(np.prod(shape)) == 0:
                arrays[name] = np.empty(shape, dtype=dtype, order="F" if fortran else "C")
            else:
                arrays[name] = np.memmap(path, dtype=dtype, mode="r", offset=handle.tell(), shape=shape,
                                         order="F" if fortran else "C")
    return arrays


def load_npz(path: Path, mmap: bool = True) -> dict[str, np.ndarray]:
    """Load an ``.npz`` written by :func:`atomic_save_npz`; arrays are memory-mapped (read-only,
    shared by every process that maps the file) unless ``mmap`` is False.

    Raises:
        ArtifactError: when the file is missing or not a valid archive.
    """
    path = Path(path)
    if not path.is_file():
        raise ArtifactError(f"{path}: artifact missing; run the stage that writes it (python -m prefstudy run --config ...)")
    try:
        if mmap:
            return _memory_map_npz(path)
        with np.load(path) as archive:
            return {key: archive[key] for key in archive.files}
    except (ValueError, OSError, EOFError, zipfile.BadZipFile) as error:
        raise ArtifactError(f"{path}: not a valid .npz archive ({type(error).__name__}: {error}); delete it and rerun its stage") from None


_HASHES: dict[tuple[str, int, int, int], str] = {}


def file_sha256(path: Path) -> str:
    """SHA-256 of a file. Freshness checks hash every upstream file, often many times per
    run (paper-scale datasets are gigabytes), so a digest is remembered for the same path,
    inode, size and modification time (nanoseconds); any write changes the last two."""
    st = os.stat(path)
    key = (str(Path(path).resolve()), st.st_ino, st.st_size, st.st_mtime_ns)
    if key not in _HASHES:
        digest = hashlib.sha256()
        with open(path, "rb") as handle:
            for block in iter(lambda: handle.read(1 << 20), b""):
                digest.update(block)
        _HASHES[key] = digest.hexdigest()
    return _HASHES[key]


PROJECT_ROOT = Path(__file__).resolve().parents[2]


def data_root() -> Path:
    """``$PREFSTUDY_DATA``, else the project's ``data/`` (wherever the caller's cwd is)."""
    return Path(os.environ.get(DATA_ROOT_ENV, PROJECT_ROOT / "data"))


_DRAWN: list[Path] = []


def record_figure(path: Path) -> None:
    """Note a figure this process wrote (the stage's manifest records its hash)."""
    _DRAWN.append(Path(path))


def drawn_figures() -> list[Path]:
    """The figures this process wrote under the figures root, each once."""
    root = figures_root().resolve()
    return [p for p in dict.fromkeys(_DRAWN) if p.resolve().is_relative_to(root) and p.is_file()]


def folder_snapshot_hash(files: dict[str, str]) -> str:
    """The identity of a folder's content as a stage read it: SHA-256 over its files' names
    and SHA-256s (``{name: sha256}``, in any order)."""
    return hashlib.sha256(json.dumps(dict(sorted(files.items()))).encode()).hexdigest()


def figures_root() -> Path:
    """``$PREFSTUDY_FIGURES``, else the project's ``figures/``."""
    return Path(os.environ.get(FIGURES_ROOT_ENV, PROJECT_ROOT / "figures"))


def stage_dir(config_name: str, stage: str) -> Path:
    return data_root() / config_name / stage


MANIFEST_KEYS = {"stage": str, "input_hash": str, "inputs": dict, "files": dict, "content_hash": str, "summary": dict}


def manifest_problem(config_name: str, stage: str) -> str | None:
    """Why a stage's recorded artifacts cannot be trusted, in one line; None when its manifest
    is well-formed and every file it lists matches its SHA-256 (or when there is no manifest)."""
    path = stage_dir(config_name, stage) / "manifest.json"
    if not path.is_file():
        return None
    try:
        manifest = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError):
        return f"{path}: damaged (not JSON)"
    if not isinstance(manifest, dict) or any(not isinstance(manifest.get(k), t) for k, t in MANIFEST_KEYS.items()):
        return f"{path}: damaged (not a stage manifest)"
    if manifest["stage"] != stage:  # a folder copied over another one, manifest and all
        return f"{path}: the manifest of stage {manifest['stage']!r} lies in the folder of {stage!r}; delete the folder to rebuild it"
    for name, digest in manifest["files"].items():
        file = path.parent / name
        if not file.is_file():
            return f"{file}: missing, though {path} lists it"
        if file_sha256(file) != digest:
            return f"{file}: changed since its stage wrote it (SHA-256 differs from {path})"
    for name, digest in manifest.get("figures", {}).items():
        file = figures_root() / name
        if not file.is_file() or file_sha256(file) != digest:
            return f"{file}: figure missing or changed since its stage drew it"
    return None


def read_manifest(config_name: str, stage: str) -> dict[str, Any] | None:
    """A stage's manifest; None when it is missing, damaged, or its files do not match it."""
    path = stage_dir(config_name, stage) / "manifest.json"
    if not path.is_file() or manifest_problem(config_name, stage) is not None:
        return None
    return json.loads(path.read_text())


def write_manifest(config_name: str, stage: str, input_hash: str, inputs: dict[str, Any], files: list[str], summary: dict[str, Any],
                   figures: list[Path] = ()) -> dict[str, Any]:
    """Record a finished stage: its inputs, the hash of each file and figure, and a summary."""
    from .. import __version__

    folder = stage_dir(config_name, stage)
    hashes = {}
    for name in files:
        if not (folder / name).is_file():
            raise ArtifactError(f"{folder / name}: the stage finished without writing this file")
        hashes[name] = file_sha256(folder / name)
    content = hashlib.sha256(json.dumps(hashes, sort_keys=True).encode()).hexdigest()
    root = figures_root()
    drawn = {str(Path(f).resolve().relative_to(root.resolve())): file_sha256(Path(f)) for f in figures}
    manifest = {
        "stage": stage,
        "package_version": __version__,
        "input_hash": input_hash,
        "inputs": inputs,
        "files": hashes,
        "content_hash": content,
        "figures": drawn,
        "summary": summary,
    }
    atomic_write_json(folder / "manifest.json", manifest)
    return manifest


def manifest_is_fresh(config_name: str, stage: str, input_hash: str) -> bool:
    """Fresh: the manifest is well-formed, every file and figure matches it, and it was made
    from these inputs."""
    manifest = read_manifest(config_name, stage)
    return manifest is not None and manifest["input_hash"] == input_hash
