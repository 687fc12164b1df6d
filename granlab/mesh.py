"""Mesh containers: a closed triangle surface read from STL, OBJ or PLY (through trimesh), placed in the container frame.

Scene::

    [container]
    kind = "mesh"
    path = "drum.stl"         # relative to the scene file's folder
    scale = 0.001             # e.g. millimetres to metres (applied first)
    rotate = [90, 0, 0]       # degrees about x, then y, then z (applied second)
    translate = [0, 0, 0.5]   # applied last

A mesh that is not watertight (an edge not shared by exactly two faces) is refused: its
inside is undefined.  The exact volume is the mesh's own (divergence theorem).

**Inside test.**  Exact and closed: a point is inside when it is inside the solid or
within ``1e-9`` of the mesh's size from its surface, so points that lie on a face (a grid
lattice on a box's faces, say) are inside, as with the analytic containers.  Two numba
kernels, both deterministic:

- *convex* meshes (``trimesh``'s ``is_convex``): the half-spaces of the distinct face
  planes, ``max(n . p - d) <= tol``;
- any other mesh: the parity of the crossings of the vertical ray above the point, over
  triangles found through a 2-D bin grid.  A ray through an edge or a vertex is counted
  by a fixed tie rule (the point is taken as moved by an infinitesimal in a fixed
  direction, which each triangle evaluates from the same edge arithmetic): every vertical
  line crosses the surface an even number of times, whatever the tessellation, and
  vertical faces (projected to a segment) never count.  Points the parity calls outside
  are tested for lying on the surface against the triangles whose box holds them.

Written here rather than taken from trimesh: its ``contains`` (a ray test a point, with
embree) takes tens of seconds for the millions of sample points of one ``open_fraction``
chunk and classifies points on faces either way; these kernels do a 60^3 grid's open
fractions in seconds (see docs/guide/containers.md).
"""

from __future__ import annotations

import functools
import hashlib
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numba import njit, prange

from .containers import Container, ContainerError
from .parameters import PATH, VECTOR, parameter

#: points this close to the surface (relative to the mesh's largest side) are inside
SURFACE_TOLERANCE = 1e-9
#: suffixes trimesh reads here
FORMATS = (".stl", ".obj", ".ply")


def placement_matrix(rotate_deg) -> np.ndarray:
    """Rotation by ``rotate_deg = (ax, ay, az)`` degrees about x, then y, then z."""
    ax, ay, az = (math.radians(float(a)) for a in rotate_deg)
    cx, sx, cy, sy, cz, sz = math.cos(ax), math.sin(ax), math.cos(ay), math.sin(ay), math.cos(az), math.sin(az)
    rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return rz @ ry @ rx


# -- kernels ---------------------------------------------------------------------------


@njit(parallel=True, cache=True)
def inside_convex(px, py, pz, normals, offsets, tol, out):
    """out[i] = max_f (n_f . p_i - d_f) <= tol."""
    for i in prange(px.size):
        ok = True
        for f in range(normals.shape[0]):
            if normals[f, 0] * px[i] + normals[f, 1] * py[i] + normals[f, 2] * pz[i] - offsets[f] > tol:
                ok = False
                break
        out[i] = ok


@njit(cache=True, inline="always")
def _edge(V, u, v, px, py):
    """Edge function of u -> v at (px, py) (> 0 left of it) and the edge's direction, from the lower index's side."""
    if u < v:
        a, b, sign = u, v, 1.0
    else:
        a, b, sign = v, u, -1.0
    ex = V[b, 0] - V[a, 0]
    ey = V[b, 1] - V[a, 1]
    e = ex * (py - V[a, 1]) - ey * (px - V[a, 0])
    return sign * e, sign * ex, sign * ey


@njit(cache=True, inline="always")
def _claims(e, dx, dy):
    """Whether an edge (oriented so the triangle is on its left) claims a point of value e: the tie rule at e == 0."""
    if e > 0.0:
        return True
    if e < 0.0:
        return False
    # on the edge: the point moved by (-1, -eps) is on the triangle's side
    return dy > 0.0 or (dy == 0.0 and dx < 0.0)


@njit(cache=True)
def _distance2(p0, p1, p2, ax, ay, az, bx, by, bz, cx, cy, cz):
    """Squared distance from a point to a triangle (Ericson, Real-Time Collision Detection, 5.1.5)."""
    abx, aby, abz = bx - ax, by - ay, bz - az
    acx, acy, acz = cx - ax, cy - ay, cz - az
    apx, apy, apz = p0 - ax, p1 - ay, p2 - az
    d1 = abx * apx + aby * apy + abz * apz
    d2 = acx * apx + acy * apy + acz * apz
    if d1 <= 0.0 and d2 <= 0.0:
        qx, qy, qz = ax, ay, az
    else:
        bpx, bpy, bpz = p0 - bx, p1 - by, p2 - bz
        d3 = abx * bpx + aby * bpy + abz * bpz
        d4 = acx * bpx + acy * bpy + acz * bpz
        vc = d1 * d4 - d3 * d2
        cpx, cpy, cpz = p0 - cx, p1 - cy, p2 - cz
        d5 = abx * cpx + aby * cpy + abz * cpz
        d6 = acx * cpx + acy * cpy + acz * cpz
        vb = d5 * d2 - d1 * d6
        va = d3 * d6 - d5 * d4
        if d3 >= 0.0 and d4 <= d3:
            qx, qy, qz = bx, by, bz
        elif vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
            t = d1 / (d1 - d3)
            qx, qy, qz = ax + t * abx, ay + t * aby, az + t * abz
        elif d6 >= 0.0 and d5 <= d6:
            qx, qy, qz = cx, cy, cz
        elif vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
            t = d2 / (d2 - d6)
            qx, qy, qz = ax + t * acx, ay + t * acy, az + t * acz
        elif va <= 0.0 and (d4 - d3) >= 0.0 and (d5 - d6) >= 0.0:
            t = (d4 - d3) / ((d4 - d3) + (d5 - d6))
            qx, qy, qz = bx + t * (cx - bx), by + t * (cy - by), bz + t * (cz - bz)
        else:
            s = va + vb + vc
            v = vb / s
            w = vc / s
            qx = ax + abx * v + acx * w
            qy = ay + aby * v + acy * w
            qz = az + abz * v + acz * w
    return (p0 - qx) ** 2 + (p1 - qy) ** 2 + (p2 - qz) ** 2


@njit(parallel=True, cache=True)
def inside_by_parity(px, py, pz, V, T, orient, box, bin_start, bin_items, origin, inv_width, nb, tol, out):
    """Vertical-ray parity with the tie rule, or on the surface within ``tol`` (see the module docstring).

    ``orient[t]`` is the sign of triangle t's projected area (0: vertical, never crossed);
    ``box[t]`` its bounding box widened by ``tol`` (xmin, xmax, ymin, ymax, zmin, zmax);
    bins are ``nb[0] x nb[1]`` cells of the xy plane from ``origin``, listing the triangles
    whose boxes meet them (CSR: ``bin_start``, ``bin_items``).
    """
    tol2 = tol * tol
    for i in prange(px.size):
        x, y, z = px[i], py[i], pz[i]
        out[i] = False
        fx = (x - origin[0]) * inv_width[0]
        fy = (y - origin[1]) * inv_width[1]
        if not (fx >= 0.0 and fy >= 0.0 and fx <= nb[0] and fy <= nb[1]):
            continue
        b = min(int(fx), nb[0] - 1) * nb[1] + min(int(fy), nb[1] - 1)
        count = 0
        on = False
        for k in range(bin_start[b], bin_start[b + 1]):
            t = bin_items[k]
            if x < box[t, 0] or x > box[t, 1] or y < box[t, 2] or y > box[t, 3]:
                continue
            i0, i1, i2 = T[t, 0], T[t, 1], T[t, 2]
            s = orient[t]
            if s != 0.0:
                e01, dx, dy = _edge(V, i0, i1, x, y)
                if _claims(s * e01, s * dx, s * dy):
                    e12, dx, dy = _edge(V, i1, i2, x, y)
                    if _claims(s * e12, s * dx, s * dy):
                        e20, dx, dy = _edge(V, i2, i0, x, y)
                        if _claims(s * e20, s * dx, s * dy):
                            w0, w1, w2 = s * e12, s * e20, s * e01
                            total = w0 + w1 + w2
                            if total > 0.0:
                                zc = (w0 * V[i0, 2] + w1 * V[i1, 2] + w2 * V[i2, 2]) / total
                            else:
                                zc = V[i0, 2]
                            if zc > z:
                                count += 1
                            if abs(zc - z) <= tol:
                                on = True
            if not on and z >= box[t, 4] and z <= box[t, 5]:
                d2 = _distance2(x, y, z, V[i0, 0], V[i0, 1], V[i0, 2], V[i1, 0], V[i1, 1], V[i1, 2],
                                V[i2, 0], V[i2, 1], V[i2, 2])
                if d2 <= tol2:
                    on = True
        out[i] = on or (count % 2 == 1)


@njit(cache=True)
def _fill_bins(box, origin, inv_width, nbx, nby):
    """CSR lists of the triangles whose (widened) boxes meet each xy bin."""
    ntri = box.shape[0]
    counts = np.zeros(nbx * nby + 1, dtype=np.int64)
    lo = np.empty((ntri, 2), dtype=np.int64)
    hi = np.empty((ntri, 2), dtype=np.int64)
    for t in range(ntri):
        lo[t, 0] = max(0, min(nbx - 1, int((box[t, 0] - origin[0]) * inv_width[0])))
        hi[t, 0] = max(0, min(nbx - 1, int((box[t, 1] - origin[0]) * inv_width[0])))
        lo[t, 1] = max(0, min(nby - 1, int((box[t, 2] - origin[1]) * inv_width[1])))
        hi[t, 1] = max(0, min(nby - 1, int((box[t, 3] - origin[1]) * inv_width[1])))
        for bx in range(lo[t, 0], hi[t, 0] + 1):
            for by in range(lo[t, 1], hi[t, 1] + 1):
                counts[bx * nby + by + 1] += 1
    start = np.cumsum(counts)
    items = np.empty(start[-1], dtype=np.int64)
    cursor = start[:-1].copy()
    for t in range(ntri):
        for bx in range(lo[t, 0], hi[t, 0] + 1):
            for by in range(lo[t, 1], hi[t, 1] + 1):
                b = bx * nby + by
                items[cursor[b]] = t
                cursor[b] += 1
    return start, items


# -- the placed mesh -------------------------------------------------------------------


@dataclass
class MeshGeometry:
    """A placed, checked mesh and what its inside test needs."""

    vertices: np.ndarray
    faces: np.ndarray
    volume: float
    convex: bool
    tolerance: float
    lower: np.ndarray
    upper: np.ndarray
    normals: np.ndarray | None = None  # convex: distinct face planes n . p <= d
    offsets: np.ndarray | None = None
    orient: np.ndarray | None = None  # otherwise: the parity kernel's arrays
    box: np.ndarray | None = None
    bin_start: np.ndarray | None = None
    bin_items: np.ndarray | None = None
    bin_origin: np.ndarray | None = None
    bin_inv_width: np.ndarray | None = None
    bin_counts: np.ndarray | None = None

    def inside(self, x, y, z) -> np.ndarray:
        bx, by, bz = np.broadcast_arrays(np.asarray(x, float), np.asarray(y, float), np.asarray(z, float))
        shape = bx.shape
        px, py, pz = (np.ascontiguousarray(a, dtype=np.float64).ravel() for a in (bx, by, bz))
        out = np.empty(px.size, dtype=np.bool_)
        if self.convex:
            inside_convex(px, py, pz, self.normals, self.offsets, self.tolerance, out)
        else:
            inside_by_parity(px, py, pz, self.vertices, self.faces, self.orient, self.box, self.bin_start,
                             self.bin_items, self.bin_origin, self.bin_inv_width, self.bin_counts, self.tolerance, out)
        return out.reshape(shape)


def _read_mesh(path: str):
    import trimesh

    try:
        loaded = trimesh.load(path, force="mesh")
    except Exception as e:  # noqa: BLE001 - trimesh raises many kinds for a bad file
        raise ContainerError(f"container 'mesh': path cannot be read as a mesh: {path}: {type(e).__name__}: {e}") from None
    if not isinstance(loaded, trimesh.Trimesh) or len(loaded.faces) == 0:
        raise ContainerError(f"container 'mesh': path holds no triangles: {path}")
    return loaded


def check_closed(mesh, path: str) -> None:
    """Refuse a mesh that is not watertight, with the count of its open and over-shared edges."""
    import trimesh

    if mesh.is_watertight:
        return
    edges = mesh.edges_sorted
    groups = trimesh.grouping.group_rows(edges)
    open_edges = sum(1 for g in groups if len(g) == 1)
    shared = sum(1 for g in groups if len(g) > 2)
    details = ", ".join(
        text for text in (f"{open_edges} open edges (holes)" if open_edges else "",
                          f"{shared} edges shared by more than two faces" if shared else "") if text
    ) or "its edges do not pair up"
    raise ContainerError(
        f"container 'mesh': path {path} is not watertight ({details}): a surface with holes has no inside; "
        "close it (e.g. trimesh.repair.fill_holes, or your CAD tool's export as a closed solid) and try again"
    )


@functools.lru_cache(maxsize=8)
def placed_geometry(path: str, sha256: str, scale: float, rotate: tuple, translate: tuple) -> MeshGeometry:
    """Read, check and place the mesh (cached per file content and placement)."""
    import trimesh

    mesh = _read_mesh(path)
    check_closed(mesh, path)
    if not mesh.is_winding_consistent:
        trimesh.repair.fix_winding(mesh)
    volume = float(mesh.volume)
    if volume < 0:
        mesh.invert()
        volume = -volume
    if not volume > 0:
        raise ContainerError(f"container 'mesh': path {path} encloses no volume")
    R = placement_matrix(rotate)
    vertices = (np.asarray(mesh.vertices, dtype=float) * scale) @ R.T + np.asarray(translate, dtype=float)
    faces = np.ascontiguousarray(mesh.faces, dtype=np.int64)
    lower, upper = vertices.min(axis=0), vertices.max(axis=0)
    tol = SURFACE_TOLERANCE * float((upper - lower).max())
    geometry = MeshGeometry(np.ascontiguousarray(vertices), faces, volume * scale**3, bool(mesh.is_convex), tol,
                            lower, upper)
    if geometry.convex:
        _prepare_planes(geometry)
    else:
        _prepare_parity(geometry)
    return geometry


def _prepare_planes(g: MeshGeometry) -> None:
    a, b, c = (g.vertices[g.faces[:, k]] for k in range(3))
    n = np.cross(b - a, c - a)
    area = np.linalg.norm(n, axis=1)
    keep = area > 1e-14 * float((g.upper - g.lower).max()) ** 2
    n = n[keep] / area[keep, None]
    d = np.einsum("ij,ij->i", n, a[keep])
    size = float((g.upper - g.lower).max())
    key = np.round(np.column_stack([n, d / size]), 9)
    _, first = np.unique(key, axis=0, return_index=True)
    g.normals = np.ascontiguousarray(n[first])
    g.offsets = np.ascontiguousarray(d[first])


def _prepare_parity(g: MeshGeometry) -> None:
    V, T = g.vertices, g.faces
    a, b, c = V[T[:, 0]], V[T[:, 1]], V[T[:, 2]]
    area2 = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (c[:, 0] - a[:, 0]) * (b[:, 1] - a[:, 1])
    g.orient = np.sign(area2).astype(np.float64)
    tri = np.stack([a, b, c], axis=1)
    box = np.empty((len(T), 6))
    box[:, 0::2] = tri.min(axis=1) - g.tolerance
    box[:, 1::2] = tri.max(axis=1) + g.tolerance
    g.box = box
    side = int(np.clip(math.ceil(math.sqrt(len(T) / 2.0)), 1, 512))
    origin = g.lower[:2] - 2 * g.tolerance
    extent = np.maximum(g.upper[:2] + 2 * g.tolerance - origin, 1e-300)
    counts = np.array([side, side], dtype=np.int64)
    inv_width = counts / extent
    g.bin_start, g.bin_items = _fill_bins(box, origin, inv_width, side, side)
    g.bin_origin, g.bin_inv_width, g.bin_counts = origin, inv_width, counts


def file_sha256(path: str) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


@dataclass(frozen=True)
class MeshContainer(Container):
    """A closed triangle mesh read from STL, OBJ or PLY, scaled, rotated and translated into the container frame.

    Equal (and hashed) on the resolved path, the file's SHA-256 and the placement, never
    on the mesh object, so open fractions are cached per file content and placement.
    """

    path: str = parameter(doc="the mesh file (STL, OBJ or PLY), relative to the scene file's folder", type=PATH)
    scale: float = parameter(1.0, "factor on the mesh's coordinates (applied first)", low=0.0, low_open=True)
    rotate: tuple[float, float, float] = parameter(
        (0.0, 0.0, 0.0), "rotation applied next: degrees about x, then y, then z", type=VECTOR)
    translate: tuple[float, float, float] = parameter(
        (0.0, 0.0, 0.0), "translation applied last, in the scene's length unit", type=VECTOR)
    sha256: str = parameter("", "SHA-256 of the file: when given, the file must match; the run records it")
    kind = "mesh"
    _geometry: MeshGeometry = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        path = Path(self.path).expanduser().resolve()
        if not path.is_file():
            raise ContainerError(f"container 'mesh': path no such file: {path}")
        if path.suffix.lower() not in FORMATS:
            raise ContainerError(
                f"container 'mesh': path must be an STL, OBJ or PLY file ({', '.join(FORMATS)}), got {path.name}"
            )
        if not (isinstance(self.scale, (int, float)) and not isinstance(self.scale, bool)
                and math.isfinite(self.scale) and self.scale > 0):
            raise ContainerError(f"container 'mesh': scale must be a number > 0, got {self.scale!r}")
        for name in ("rotate", "translate"):
            value = getattr(self, name)
            if not (isinstance(value, (tuple, list)) and len(value) == 3
                    and all(isinstance(v, (int, float)) and math.isfinite(v) for v in value)):
                raise ContainerError(f"container 'mesh': {name} must be three numbers [x, y, z], got {value!r}")
            object.__setattr__(self, name, tuple(float(v) for v in value))
        digest = file_sha256(str(path))
        if self.sha256 and self.sha256.lower() != digest:
            raise ContainerError(
                f"container 'mesh': sha256 does not match the file {path} (the file's is {digest})"
            )
        object.__setattr__(self, "path", str(path))
        object.__setattr__(self, "scale", float(self.scale))
        object.__setattr__(self, "sha256", digest)
        object.__setattr__(self, "_geometry",
                           placed_geometry(str(path), digest, self.scale, self.rotate, self.translate))

    def params(self) -> dict:
        return {"path": self.path, "scale": self.scale, "rotate": list(self.rotate),
                "translate": list(self.translate), "sha256": self.sha256}

    @property
    def convex(self) -> bool:
        return self._geometry.convex

    def inside(self, x, y, z):
        return self._geometry.inside(x, y, z)

    @property
    def volume(self):
        return self._geometry.volume

    @property
    def bounds(self):
        return self._geometry.lower.copy(), self._geometry.upper.copy()
