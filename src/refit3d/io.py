"""Fragment I/O: read point clouds and meshes, write PLY and JSON atomically.

Only this module, :mod:`refit3d.report` and :mod:`refit3d.cli` touch files.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import tempfile
import warnings
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from refit3d._validate import as_points
from refit3d.errors import InputError

__all__ = [
    "FRAGMENT_EXTENSIONS",
    "Fragment",
    "atomic_output",
    "read_fragment",
    "read_folder",
    "read_polyline",
    "write_json",
    "write_ply",
]

#: File extensions read as fragments (lower case, with the dot).
FRAGMENT_EXTENSIONS = (".ply", ".pcd", ".xyz", ".txt", ".pts", ".csv", ".obj", ".stl", ".off", ".npy")
_MESH_EXTENSIONS = (".obj", ".stl", ".off")
#: Fewest points a fragment may have (a k-neighbourhood needs a few).
MIN_FRAGMENT_POINTS = 10


@dataclass(frozen=True, eq=False)
class Fragment:
    """One scanned fragment in its own coordinate frame.

    Attributes
    ----------
    name : str
        File stem; unique within a folder.
    file : str
        File name (no directory).
    points : ndarray of shape (N, 3), float64
        Point (or mesh vertex) coordinates, in file order.
    normals : ndarray of shape (N, 3), float64, or None
        Per-point normals when the file has them.
    faces : ndarray of shape (F, 3), int64, or None
        Triangles when the file is a mesh.
    """

    name: str
    file: str
    points: np.ndarray
    normals: np.ndarray | None = None
    faces: np.ndarray | None = None


# ---------------------------------------------------------------------------- reading


def read_fragment(path: str | os.PathLike, *, min_points: int = MIN_FRAGMENT_POINTS) -> Fragment:
    """Read one fragment file.

    Parameters
    ----------
    path : path-like
        A ``.ply .pcd .xyz .txt .pts .csv .obj .stl .off .npy`` file.
    min_points : int
        Fewest points accepted.

    Returns
    -------
    Fragment

    Raises
    ------
    InputError
        Missing file, unknown extension, unreadable or truncated file, no points, too few
        points, NaN/inf coordinates, wrong dimensionality. The message starts with the path.
    """
    p = Path(path)
    if not p.exists():
        raise InputError(f"{p}: no such file")
    if p.is_dir():
        raise InputError(f"{p}: is a folder, expected a fragment file")
    ext = p.suffix.lower()
    if ext not in FRAGMENT_EXTENSIONS:
        raise InputError(
            f"{p}: unknown extension {p.suffix!r} (expected one of {' '.join(FRAGMENT_EXTENSIONS)})"
        )
    normals = faces = None
    try:
        if ext == ".ply":
            pts, normals, faces = _read_ply(p)
        elif ext == ".pcd":
            pts, normals = _read_pcd(p)
        elif ext in _MESH_EXTENSIONS:
            pts, faces = _read_mesh(p)
        elif ext == ".npy":
            pts = _read_npy(p)
        else:
            pts = _read_text_points(p)
    except InputError:
        raise
    except (OSError, ValueError, IndexError, KeyError, EOFError, TypeError) as exc:
        raise InputError(f"{p}: unreadable or truncated {ext} file ({exc})") from None
    points = as_points(pts, name=str(p), min_points=min_points)
    if normals is not None:
        normals = np.asarray(normals, dtype=np.float64)
        if normals.shape != points.shape or not np.isfinite(normals).all():
            normals = None
    return Fragment(name=p.stem, file=p.name, points=points, normals=normals, faces=faces)


def read_folder(folder: str | os.PathLike, *, min_fragments: int = 1) -> list[Fragment]:
    """Read every fragment file of a folder, in sorted file-name order.

    Files whose extension is not a fragment format (a README, ``ground_truth.json``) are
    skipped.

    Raises
    ------
    InputError
        Missing folder, fewer than `min_fragments` fragment files, two files with the same
        stem, or any bad fragment file.
    """
    d = Path(folder)
    if not d.exists():
        raise InputError(f"{d}: no such folder")
    if not d.is_dir():
        raise InputError(f"{d}: is not a folder")
    files = sorted(
        f for f in d.iterdir() if f.is_file() and f.suffix.lower() in FRAGMENT_EXTENSIONS
    )
    if len(files) < min_fragments:
        raise InputError(
            f"{d}: holds {len(files)} fragment file(s), at least {min_fragments} needed "
            f"(formats: {' '.join(FRAGMENT_EXTENSIONS)})"
        )
    seen: dict[str, str] = {}
    for f in files:
        if f.stem in seen:
            raise InputError(f"{d}: duplicate fragment name {f.stem!r} ({seen[f.stem]} and {f.name})")
        seen[f.stem] = f.name
    return [read_fragment(f) for f in files]


def read_polyline(path: str | os.PathLike) -> np.ndarray:
    """Read an ordered polyline (one ``x y z`` point per line, or any fragment format).

    Returns
    -------
    points : ndarray of shape (M, 3), float64, in file order.
    """
    return read_fragment(path, min_points=4).points


def _read_ply(p: Path) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
    from plyfile import PlyData, PlyParseError

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # plyfile warns on empty list elements
            ply = PlyData.read(str(p))
    except PlyParseError as exc:
        raise InputError(f"{p}: not a valid PLY file ({exc})") from None
    names = [e.name for e in ply.elements]
    if "vertex" not in names:
        raise InputError(f"{p}: PLY file has no 'vertex' element")
    v = ply["vertex"].data
    fields = v.dtype.names or ()
    if not all(c in fields for c in "xyz"):
        raise InputError(f"{p}: PLY vertices lack x, y, z properties (have {', '.join(fields)})")
    pts = np.column_stack([np.asarray(v[c], dtype=np.float64) for c in "xyz"])
    normals = None
    if all(c in fields for c in ("nx", "ny", "nz")):
        normals = np.column_stack([np.asarray(v[c], dtype=np.float64) for c in ("nx", "ny", "nz")])
    faces = None
    if "face" in names and len(ply["face"].data):
        fd = ply["face"].data
        prop = fd.dtype.names[0]
        tris = [np.asarray(f, dtype=np.int64) for f in fd[prop] if len(f) == 3]
        if tris:
            faces = np.vstack(tris)
    return pts, normals, faces


_PCD_TYPES = {("F", 4): "f4", ("F", 8): "f8", ("I", 1): "i1", ("I", 2): "i2", ("I", 4): "i4",
              ("I", 8): "i8", ("U", 1): "u1", ("U", 2): "u2", ("U", 4): "u4", ("U", 8): "u8"}


def _read_pcd(p: Path) -> tuple[np.ndarray, np.ndarray | None]:
    raw = p.read_bytes()
    header: dict[str, list[str]] = {}
    pos = 0
    while True:
        end = raw.find(b"\n", pos)
        if end < 0:
            raise InputError(f"{p}: PCD header has no DATA line")
        line = raw[pos:end].decode("ascii", errors="replace").strip()
        pos = end + 1
        if not line or line.startswith("#"):
            continue
        key, *vals = line.split()
        header[key.upper()] = vals
        if key.upper() == "DATA":
            break
    try:
        fields = header["FIELDS"]
        sizes = [int(s) for s in header["SIZE"]]
        types = header["TYPE"]
        counts = [int(c) for c in header.get("COUNT", ["1"] * len(fields))]
        n = int(header.get("POINTS", [0])[0]) or int(header["WIDTH"][0]) * int(header.get("HEIGHT", ["1"])[0])
    except (KeyError, ValueError, IndexError) as exc:
        raise InputError(f"{p}: PCD header incomplete ({exc})") from None
    if not all(c in fields for c in "xyz"):
        raise InputError(f"{p}: PCD has no x, y, z fields (has {', '.join(fields)})")
    mode = header["DATA"][0].lower()
    if mode == "ascii":
        text = raw[pos:].decode("ascii", errors="replace")
        rows = [r.split() for r in text.splitlines() if r.strip()]
        width = sum(counts)
        if len(rows) < n or any(len(r) < width for r in rows[:n]):
            raise InputError(f"{p}: PCD declares {n} points but the data is truncated")
        table = np.array([r[:width] for r in rows[:n]], dtype=np.float64)
        cols = np.cumsum([0] + counts)
        col = {f: table[:, cols[i]] for i, f in enumerate(fields)}
    elif mode == "binary":
        dt = np.dtype([(f if c == 1 else f"{f}", "<" + _PCD_TYPES[(t.upper(), s)], (c,) if c > 1 else ())
                       for f, s, t, c in zip(fields, sizes, types, counts, strict=False)])
        need = dt.itemsize * n
        if len(raw) - pos < need:
            raise InputError(f"{p}: PCD declares {n} points but the binary data is truncated")
        arr = np.frombuffer(raw, dtype=dt, count=n, offset=pos)
        col = {f: arr[f] for f in fields}
    else:
        raise InputError(f"{p}: PCD DATA {mode!r} is not supported (use ascii or binary)")
    pts = np.column_stack([np.asarray(col[c], dtype=np.float64) for c in "xyz"])
    normals = None
    if all(c in col for c in ("normal_x", "normal_y", "normal_z")):
        normals = np.column_stack([np.asarray(col[c], dtype=np.float64)
                                   for c in ("normal_x", "normal_y", "normal_z")])
    return pts, normals


def _read_mesh(p: Path) -> tuple[np.ndarray, np.ndarray | None]:
    import trimesh

    try:
        mesh = trimesh.load(str(p), force="mesh", process=False)
    except Exception as exc:  # trimesh raises many types for corrupt files
        raise InputError(f"{p}: unreadable mesh ({type(exc).__name__}: {exc})") from None
    verts = np.asarray(getattr(mesh, "vertices", np.empty((0, 3))), dtype=np.float64)
    faces = np.asarray(getattr(mesh, "faces", np.empty((0, 3))), dtype=np.int64)
    return verts, (faces if faces.size else None)


def _read_npy(p: Path) -> np.ndarray:
    try:
        a = np.load(str(p), allow_pickle=False)
    except ValueError as exc:
        raise InputError(f"{p}: not a plain numeric .npy array ({exc})") from None
    a = np.asarray(a)
    if a.ndim == 2 and a.shape[1] > 3 and np.issubdtype(a.dtype, np.number):
        a = a[:, :3]
    return a


_NUM = re.compile(r"^[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?$|^[+-]?(nan|inf|infinity)$", re.I)


def _read_text_points(p: Path) -> np.ndarray:
    rows: list[list[float]] = []
    with open(p, encoding="utf-8", errors="replace") as fh:
        for lineno, line in enumerate(fh, 1):
            s = line.strip()
            if not s or s.startswith(("#", "//", "%")):
                continue
            toks = [t for t in re.split(r"[,\s;]+", s) if t]
            if not all(_NUM.match(t) for t in toks[:3]):
                if rows:
                    raise InputError(f"{p}: line {lineno} is not numeric: {s[:60]!r}")
                continue  # a header line before the data
            if len(toks) < 3:
                if len(toks) == 1 and not rows:
                    continue  # a point count line (.pts files)
                raise InputError(f"{p}: line {lineno} has {len(toks)} value(s), expected x y z")
            rows.append([float(t) for t in toks[:3]])
    if not rows:
        raise InputError(f"{p}: contains no points")
    return np.asarray(rows, dtype=np.float64)


# ---------------------------------------------------------------------------- writing


@contextlib.contextmanager
def atomic_output(path: str | os.PathLike, mode: str = "wb") -> Iterator:
    """Open a temporary file beside `path`; on success rename it onto `path`.

    An interrupted or failed write leaves `path` as it was and no temporary file.
    """
    dst = Path(path)
    dst.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{dst.name}.", suffix=".tmp", dir=dst.parent)
    try:
        with os.fdopen(fd, mode) as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, dst)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def write_json(path: str | os.PathLike, obj: object) -> None:
    """Write `obj` as indented JSON, atomically."""
    with atomic_output(path, "w") as fh:
        json.dump(obj, fh, indent=1)
        fh.write("\n")


def write_ply(
    path: str | os.PathLike, points: np.ndarray, *, colors: np.ndarray | None = None
) -> None:
    """Write a binary little-endian PLY point cloud, atomically.

    Parameters
    ----------
    points : ndarray of shape (N, 3)
        Coordinates, written as float64 ("double") to keep precision.
    colors : ndarray of shape (N, 3), uint8, optional
        Per-point RGB.
    """
    from plyfile import PlyData, PlyElement

    pts = as_points(points, name="points")
    fields = [("x", "f8"), ("y", "f8"), ("z", "f8")]
    if colors is not None:
        colors = np.asarray(colors)
        if colors.shape != pts.shape:
            raise InputError(f"colors: expected shape {pts.shape}, got {colors.shape}")
        fields += [("red", "u1"), ("green", "u1"), ("blue", "u1")]
    arr = np.empty(len(pts), dtype=fields)
    arr["x"], arr["y"], arr["z"] = pts.T
    if colors is not None:
        arr["red"], arr["green"], arr["blue"] = np.clip(colors, 0, 255).astype(np.uint8).T
    with atomic_output(path, "wb") as fh:
        PlyData([PlyElement.describe(arr, "vertex")], text=False, byte_order="<").write(fh)
