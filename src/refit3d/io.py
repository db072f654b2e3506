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
FRAGMENT_EXTENSIONS = (
    ".ply", ".pcd", ".xyz", ".txt", ".pts", ".csv", ".obj", ".stl", ".off", ".npy",
)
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
    if p.stat().st_size == 0:
        raise InputError(f"{p}: empty file")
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
    except MemoryError:
        raise InputError(f"{p}: the sizes declared in the file do not fit in memory") from None
    points = as_points(pts, name=str(p), min_points=min_points)
    if normals is not None:
        normals = np.asarray(normals, dtype=np.float64)
        if normals.shape != points.shape or not np.isfinite(normals).all():
            normals = None
    return Fragment(name=p.stem, file=p.name, points=points, normals=normals, faces=faces)


def read_folder(folder: str | os.PathLike, *, min_fragments: int = 1) -> list[Fragment]:
    """Read every fragment file of a folder, in sorted file-name order.

    Files whose extension is not a fragment format (a README, ``ground_truth.json``) and
    hidden files (``.name``, e.g. macOS ``._a.ply`` or an unfinished temporary file) are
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
        f for f in d.iterdir()
        if f.is_file() and f.suffix.lower() in FRAGMENT_EXTENSIONS and not f.name.startswith(".")
    )
    if len(files) < min_fragments:
        raise InputError(
            f"{d}: holds {len(files)} fragment file(s), at least {min_fragments} needed "
            f"(formats: {' '.join(FRAGMENT_EXTENSIONS)})"
        )
    seen: dict[str, str] = {}
    for f in files:
        if f.stem in seen:
            raise InputError(
                f"{d}: duplicate fragment name {f.stem!r} ({seen[f.stem]} and {f.name})"
            )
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

    fast = _read_ply_ascii_vertices(p)
    if fast is not None:
        return fast
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # plyfile warns on empty list elements
            ply = PlyData.read(str(p))
    except PlyParseError as exc:
        what = "truncated" if "end-of-file" in str(exc) else "not a valid"
        raise InputError(f"{p}: {what} PLY file ({exc})") from None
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
        fnames = fd.dtype.names or ()
        prop = next((c for c in ("vertex_indices", "vertex_index") if c in fnames), None)
        if prop is None:  # any list property
            prop = next((c for c in fnames if fd.dtype[c] == np.dtype(object)), None)
        if prop is not None:
            faces = _triangulate(p, list(fd[prop]), len(pts))
    return pts, normals, faces


_PLY_SCALARS = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1", "short": "i2", "int16": "i2",
    "ushort": "u2", "uint16": "u2", "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}


def _read_ply_ascii_vertices(p: Path) -> tuple[np.ndarray, np.ndarray | None, None] | None:
    """Fast path for an ASCII PLY whose first element is 'vertex' (scalar properties) and
    that has no 'face' element, e.g. a range scan with a ``range_grid`` element: read the
    vertex lines only, values rounded to their declared type as plyfile does. None when
    the file is anything else or irregular (plyfile then reads it, with its messages)."""
    with open(p, "rb") as fh:
        if fh.readline().strip() != b"ply":
            return None
        header: list[list[str]] = []
        for _ in range(10_000):
            line = fh.readline()
            if not line:
                return None
            toks = line.decode("ascii", errors="replace").split()
            if toks and toks[0] == "end_header":
                break
            header.append(toks)
        else:
            return None
        if ["format", "ascii", "1.0"] not in header:
            return None
        elements = [t for t in header if t and t[0] == "element"]
        first_is_vertex = bool(elements) and elements[0][1:2] == ["vertex"]
        if not first_is_vertex or any(e[1:2] == ["face"] for e in elements):
            return None
        props: list[tuple[str, str]] = []
        for t in header[header.index(elements[0]) + 1:]:
            if not t or t[0] in ("comment", "obj_info"):
                continue
            if t[0] != "property":
                break
            if len(t) != 3 or t[1] not in _PLY_SCALARS:
                return None  # a list property in the vertex element
            props.append((t[2], _PLY_SCALARS[t[1]]))
        try:
            n = int(elements[0][2])
        except (IndexError, ValueError):
            return None
        rows = []
        for _ in range(n):  # a count larger than the file stops at its end
            r = fh.readline()
            if not r:
                raise InputError(
                    f"{p}: truncated PLY file (declares {n} vertices, ends after {len(rows)})"
                )
            if len(r.split()) != len(props):
                return None
            rows.append(r)
    if n == 0:
        return None
    try:
        vals = np.array(b" ".join(rows).split(), dtype=np.float64).reshape(n, len(props))
    except ValueError:
        return None
    col = {name: vals[:, j].astype(t).astype(np.float64) for j, (name, t) in enumerate(props)}
    if not all(c in col for c in "xyz"):
        return None
    pts = np.column_stack([col[c] for c in "xyz"])
    normals = None
    if all(c in col for c in ("nx", "ny", "nz")):
        normals = np.column_stack([col[c] for c in ("nx", "ny", "nz")])
    return pts, normals, None


def _triangulate(p: Path, polygons: list, n_vertices: int) -> np.ndarray | None:
    """Fan-triangulate polygons (sequences of 0-based vertex indices), in file order."""
    tris: list[np.ndarray] = []
    for poly in polygons:
        f = np.asarray(poly, dtype=np.int64).ravel()
        if len(f) >= 3:
            tris.append(np.column_stack([np.full(len(f) - 2, f[0]), f[1:-1], f[2:]]))
    if not tris:
        return None
    faces = np.vstack(tris)
    if faces.min() < 0 or faces.max() >= n_vertices:
        raise InputError(
            f"{p}: a face refers to vertex index "
            f"{int(faces.min() if faces.min() < 0 else faces.max())} (0-based) but the file has "
            f"{n_vertices} vertices"
        )
    return faces


_PCD_TYPES = {("F", 4): "f4", ("F", 8): "f8", ("I", 1): "i1", ("I", 2): "i2", ("I", 4): "i4",
              ("I", 8): "i8", ("U", 1): "u1", ("U", 2): "u2", ("U", 4): "u4", ("U", 8): "u8"}


def _read_pcd(p: Path) -> tuple[np.ndarray, np.ndarray | None]:
    raw = p.read_bytes()
    header: dict[str, list[str]] = {}
    pos = 0
    while True:
        end = raw.find(b"\n", pos)
        if end < 0:
            if pos >= len(raw):
                raise InputError(f"{p}: PCD header has no DATA line")
            end = len(raw)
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
        n = int(header.get("POINTS", [0])[0]) or (
            int(header["WIDTH"][0]) * int(header.get("HEIGHT", ["1"])[0])
        )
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
        col = {}
        for i, f in enumerate(fields):
            col.setdefault(f, table[:, cols[i]])
    elif mode == "binary":
        if not len(fields) == len(sizes) == len(types) == len(counts):
            raise InputError(f"{p}: PCD header FIELDS, SIZE, TYPE and COUNT differ in length")
        try:
            codes = [_PCD_TYPES[(t.upper(), s)] for s, t in zip(sizes, types, strict=True)]
        except KeyError as exc:
            raise InputError(f"{p}: PCD field type/size {exc} is not supported") from None
        # unique dtype names: PCL pads with repeated "_" fields
        dt = np.dtype([(f"{i}:{f}", "<" + code, (c,) if c > 1 else ())
                       for i, (f, code, c) in enumerate(zip(fields, codes, counts, strict=True))])
        need = dt.itemsize * n
        if len(raw) - pos < need:
            raise InputError(f"{p}: PCD declares {n} points but the binary data is truncated")
        arr = np.frombuffer(raw, dtype=dt, count=n, offset=pos)
        col = {}
        for i, f in enumerate(fields):
            col.setdefault(f, arr[f"{i}:{f}"])
    else:
        raise InputError(f"{p}: PCD DATA {mode!r} is not supported (use ascii or binary)")
    pts = np.column_stack([np.asarray(col[c], dtype=np.float64) for c in "xyz"])
    normals = None
    if all(c in col for c in ("normal_x", "normal_y", "normal_z")):
        normals = np.column_stack([np.asarray(col[c], dtype=np.float64)
                                   for c in ("normal_x", "normal_y", "normal_z")])
    return pts, normals


def _read_mesh(p: Path) -> tuple[np.ndarray, np.ndarray | None]:
    """Vertices and triangles of an OBJ/OFF/STL file, read by trimesh.

    OBJ and OFF vertices come in file order (OBJ vertices referenced by no face included,
    except as noted below for textured OBJ);
    STL, which repeats every vertex in each facet, has equal vertices merged in order of first
    appearance. Polygons are triangulated by trimesh (``(a, b, c), (c, d, a)`` for a quad).
    """
    ext = p.suffix.lower()
    try:
        import trimesh
    except ImportError:
        raise InputError(f"{p}: reading {ext} meshes needs trimesh (pip install trimesh)") from None
    # OBJ: maintain_order keeps the file's vertex list instead of dropping the vertices no face
    # uses and splitting those with several texture coordinates; materials (other files) are
    # not needed. Known trimesh limits: relative (negative) face indices count back from the end
    # of the file, not from the latest vertex; with texture coordinates, vertices after the
    # last one a face uses are dropped.
    kw = {"maintain_order": True, "skip_materials": True} if ext == ".obj" else {}
    try:
        scene = trimesh.load_scene(str(p), file_type=ext[1:], process=False, **kw)
    except MemoryError:
        raise
    except Exception as exc:  # trimesh's loaders raise any type (NameError, IndexError, ...)
        raise InputError(f"{p}: unreadable mesh ({_trimesh_failure(exc)})") from None
    parts = [g for g in scene.geometry.values() if len(g.vertices)]
    if not parts:
        raise InputError(f"{p}: unreadable mesh (trimesh found no vertices: empty, or not "
                         f"a {ext} file)")
    verts: list[np.ndarray] = []
    tris: list[np.ndarray] = []
    offset = 0
    for g in parts:  # Trimesh, or PointCloud for an OBJ without faces
        v = np.asarray(g.vertices, dtype=np.float64)
        if v.ndim != 2 or v.shape[1] != 3:
            raise InputError(f"{p}: unreadable mesh (trimesh read vertices of {v.shape[-1]} "
                             "coordinates, expected x y z)")
        f = getattr(g, "faces", None)
        if f is not None and len(f):
            tris.append(np.asarray(f, dtype=np.int64).reshape(-1, 3) + offset)
        verts.append(v)
        offset += len(v)
    pts = np.vstack(verts)
    faces = np.vstack(tris) if tris else None
    if faces is not None and (faces.min() < 0 or faces.max() >= len(pts)):
        raise InputError(f"{p}: unreadable mesh (a face refers to a vertex that does not exist)")
    # STL repeats each vertex per facet; an OBJ with several materials comes as one part per
    # material, each holding the file's whole vertex list: merge equal vertices back (which
    # also merges any vertex such a file repeats).
    if ext == ".stl" or len(parts) > 1:
        pts, faces = _merge_equal_vertices(pts, faces)
    return pts, faces


def _trimesh_failure(exc: Exception) -> str:
    """Why trimesh failed, including what it was handling then (STL: the binary attempt)."""
    chain: list[BaseException] = []
    e: BaseException | None = exc
    while e is not None and len(chain) < 4:
        chain.append(e)
        e = e.__context__
    if not isinstance(exc, ImportError):
        return f"{type(exc).__name__}: {exc}"
    # a garbage file makes trimesh import an optional module to guess a text encoding
    why = f"trimesh needs the optional module {exc.name!r}, which is not installed"
    if any(isinstance(c, UnicodeDecodeError) for c in chain):
        why = f"not UTF-8 text (binary or corrupt data?) and {why}, to try other encodings"
    earlier = [str(c) for c in chain[1:] if not isinstance(c, (UnicodeDecodeError, ImportError))]
    return "; ".join([*earlier[::-1], why])


def _merge_equal_vertices(
    pts: np.ndarray, faces: np.ndarray | None
) -> tuple[np.ndarray, np.ndarray | None]:
    """Merge exactly equal vertices, keeping the order of first appearance; faces re-indexed.

    (trimesh's ``merge_vertices`` merges to a rounding tolerance, not exactly.)
    """
    _, first, inverse = np.unique(pts, axis=0, return_index=True, return_inverse=True)
    order = np.argsort(first)  # unique rows sorted by first appearance
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    new_index = rank[inverse.ravel()].astype(np.int64)
    return pts[first[order]], None if faces is None else new_index[faces]


def _is_text(p: Path) -> bool:
    with open(p, "rb") as fh:
        head = fh.read(4096)
    return b"\0" not in head


def _read_npy(p: Path) -> np.ndarray:
    with open(p, "rb") as fh:
        if fh.read(6) != b"\x93NUMPY":
            raise InputError(f"{p}: not a .npy file (no NUMPY magic; .npz is not supported)")
    try:
        a = np.load(str(p), allow_pickle=False)
    except ValueError as exc:
        raise InputError(f"{p}: not a plain numeric .npy array ({exc})") from None
    a = np.asarray(a)
    if a.dtype.names and all(c in a.dtype.names for c in "xyz"):  # structured x, y, z
        a = np.column_stack([np.asarray(a[c], dtype=np.float64).ravel() for c in "xyz"])
    if a.ndim == 2 and a.shape[1] > 3 and np.issubdtype(a.dtype, np.number):
        a = a[:, :3]
    return a


_NUM = re.compile(r"^[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?$|^[+-]?(nan|inf|infinity)$", re.I)


def _read_text_points(p: Path) -> np.ndarray:
    if not _is_text(p):
        raise InputError(f"{p}: not a text file of x y z lines (binary data)")
    lines = p.read_text(encoding="utf-8-sig", errors="replace").splitlines()
    start = _text_data_start(lines)
    if start is not None:
        fast = _text_table_fast(lines[start:])
        if fast is not None:
            return fast
    rows: list[list[float]] = []  # line by line: exact errors, ragged or labelled columns
    for lineno, line in enumerate(lines, 1):
        s = line.strip()
        if not s or s.startswith(_COMMENTS):
            continue
        toks = _tokens(s)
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


_COMMENTS = ("#", "//", "%")


def _tokens(s: str) -> list[str]:
    return [t for t in re.split(r"[,\s;]+", s) if t]


def _text_data_start(lines: list[str]) -> int | None:
    """Index of the first data line, skipping exactly what the line-by-line reader skips."""
    for i, line in enumerate(lines):
        s = line.strip()
        if not s or s.startswith(_COMMENTS):
            continue
        toks = _tokens(s)
        if all(_NUM.match(t) for t in toks[:3]):
            if len(toks) >= 3:
                return i
            if len(toks) != 1:
                return None
    return None


def _text_table_fast(body: list[str]) -> np.ndarray | None:
    """Vectorized reading when every line from the first data line on has the same number of
    numeric columns; None otherwise (the line-by-line reader then decides)."""
    while body and not body[-1].strip():
        body = body[:-1]
    rows = "\n".join(body).replace(",", " ").replace(";", " ").split("\n")
    ncol = len(rows[0].split())
    if any(len(r.split()) != ncol for r in rows):
        return None
    try:
        vals = np.array(" ".join(rows).split(), dtype=np.float64)
    except ValueError:
        return None
    return vals.reshape(-1, ncol)[:, :3]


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
        # mkstemp makes the file private (0600); give it the usual umask permissions
        mode_bits = 0o666 & ~_umask()
        if hasattr(os, "fchmod"):
            os.fchmod(fd, mode_bits)
        else:
            os.chmod(tmp, mode_bits)
        with os.fdopen(fd, mode, **({} if "b" in mode else {"encoding": "utf-8"})) as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, dst)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def _umask() -> int:
    """The process umask, read without changing it.

    ``os.umask`` can only be read by setting it, and the umask is process-wide: another thread
    creating a file in between would get the temporary value. Linux shows it in
    /proc/self/status (since 4.7); elsewhere the usual 0o022 is assumed.
    """
    try:
        with open("/proc/self/status", encoding="ascii", errors="replace") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    return 0o022


def write_json(path: str | os.PathLike, obj: object) -> None:
    """Write `obj` as indented UTF-8 JSON, atomically (numpy scalars and arrays allowed)."""
    with atomic_output(path, "w") as fh:
        json.dump(obj, fh, indent=1, default=_json_default)
        fh.write("\n")


def _json_default(o: object) -> object:
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"Object of type {type(o).__name__} is not JSON serializable")


def write_ply(
    path: str | os.PathLike, points: np.ndarray, *, colors: np.ndarray | None = None
) -> None:
    """Write a binary little-endian PLY point cloud, atomically.

    Parameters
    ----------
    points : ndarray of shape (N, 3)
        Coordinates, written as float64 ("double") to keep precision.
    colors : ndarray of shape (N, 3), optional
        Per-point RGB: integers 0-255, or floats in [0, 1] (as matplotlib gives), which are
        scaled by 255 and rounded. Values outside 0-255 are clipped.
    """
    from plyfile import PlyData, PlyElement

    pts = as_points(points, name="points")
    fields = [("x", "f8"), ("y", "f8"), ("z", "f8")]
    if colors is not None:
        colors = np.asarray(colors)
        if colors.shape != pts.shape:
            raise InputError(f"colors: expected shape {pts.shape}, got {colors.shape}")
        if not np.issubdtype(colors.dtype, np.number) or not np.isfinite(colors).all():
            raise InputError("colors: expected finite numeric RGB values")
        if np.issubdtype(colors.dtype, np.floating):
            if colors.size and colors.min() >= 0 and colors.max() <= 1:
                colors = colors * 255.0
            colors = np.rint(colors)
        fields += [("red", "u1"), ("green", "u1"), ("blue", "u1")]
    arr = np.empty(len(pts), dtype=fields)
    arr["x"], arr["y"], arr["z"] = pts.T
    if colors is not None:
        arr["red"], arr["green"], arr["blue"] = np.clip(colors, 0, 255).astype(np.uint8).T
    with atomic_output(path, "wb") as fh:
        PlyData([PlyElement.describe(arr, "vertex")], text=False, byte_order="<").write(fh)
