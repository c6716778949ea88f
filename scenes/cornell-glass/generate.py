#!/usr/bin/env python3
"""Generate the cornell-glass scene (deterministic, Python 3 stdlib only).

The Cornell box of ../cornell-box (same published geometry, light, camera and
colours, imported from ../cornell-box/generate.py) with two changes:
  * the tall block is an ideal mirror (illum 3, Ks 0.95, Kd 0);
  * the short block is removed and replaced by a glass sphere (illum 7, Ni 1.5),
    a geodesic icosphere of radius 90 with per-vertex normals (`vn`), centred
    over the centre of the short block's footprint and resting on the floor.

    python3 generate.py     # writes cornell-glass.obj/.mtl/.toml and mitsuba/*.obj

This file also holds the mesh helpers (icosphere, boxes, checks, OBJ/MTL writer)
used by ../delta-mix/generate.py and ../embree-cornell-glass/generate.py.
"""
import importlib.util
import math
import os

HERE = os.path.dirname(os.path.abspath(__file__))

# ---------------------------------------------------------------- vector helpers


def sub(a, b):
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


def add(a, b):
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2])


def scale(a, s):
    return (a[0] * s, a[1] * s, a[2] * s)


def cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def normalize(a):
    s = 1.0 / math.sqrt(dot(a, a))
    return (a[0] * s, a[1] * s, a[2] * s)


def fmt(x):
    s = "%.6g" % x
    return "0" if s == "-0" else s


# ---------------------------------------------------------------- meshes


def icosphere(n):
    """Geodesic unit sphere: every icosahedron edge split into n segments.

    Returns (points, triangles): 10*n^2 + 2 points on the unit sphere and 20*n^2
    triangles wound counter-clockwise seen from outside; shared edges share
    vertices, so the mesh is watertight.
    """
    t = (1.0 + math.sqrt(5.0)) / 2.0
    base = [normalize(p) for p in [(-1, t, 0), (1, t, 0), (-1, -t, 0), (1, -t, 0),
                                   (0, -1, t), (0, 1, t), (0, -1, -t), (0, 1, -t),
                                   (t, 0, -1), (t, 0, 1), (-t, 0, -1), (-t, 0, 1)]]
    faces = [(0, 11, 5), (0, 5, 1), (0, 1, 7), (0, 7, 10), (0, 10, 11),
             (1, 5, 9), (5, 11, 4), (11, 10, 2), (10, 7, 6), (7, 1, 8),
             (3, 9, 4), (3, 4, 2), (3, 2, 6), (3, 6, 8), (3, 8, 9),
             (4, 9, 5), (2, 4, 11), (6, 2, 10), (8, 6, 7), (9, 8, 1)]
    index, points, tris = {}, [], []

    def vertex(weights):
        key = tuple(sorted((vid, w) for vid, w in weights if w))
        i = index.get(key)
        if i is None:
            p = (0.0, 0.0, 0.0)
            for vid, w in key:
                p = add(p, scale(base[vid], w))
            i = index[key] = len(points)
            points.append(normalize(p))
        return i

    for a, b, c in faces:
        if dot(cross(sub(base[b], base[a]), sub(base[c], base[a])), base[a]) < 0:
            b, c = c, b
        grid = {}
        for i in range(n + 1):
            for j in range(n + 1 - i):
                grid[i, j] = vertex(((a, n - i - j), (b, i), (c, j)))
        for i in range(n):
            for j in range(n - i):
                tris.append((grid[i, j], grid[i + 1, j], grid[i, j + 1]))
                if i + j < n - 1:
                    tris.append((grid[i + 1, j], grid[i + 1, j + 1], grid[i, j + 1]))
    return points, tris


def sphere(centre, radius, n):
    """Icosphere mesh: (positions, unit radial vertex normals, outward triangles)."""
    unit, tris = icosphere(n)
    return [add(centre, scale(p, radius)) for p in unit], list(unit), tris


def box(centre_xz, size, y0=0.0, angle_deg=0.0, bottom=True):
    """Box of size (sx, sy, sz) standing at height y0, rotated by angle_deg about +y
    (counter-clockwise seen from above, i.e. x towards -z) around its vertical axis
    through centre_xz. Returns (positions, triangles), faces wound outward; without
    `bottom` the box is open below (like the Cornell blocks)."""
    sx, sy, sz = size
    c, s = math.cos(math.radians(angle_deg)), math.sin(math.radians(angle_deg))
    pos = []
    for k in range(8):
        lx = (sx if k & 1 else -sx) / 2
        ly = y0 + (sy if k & 2 else 0.0)
        lz = (sz if k & 4 else -sz) / 2
        pos.append((centre_xz[0] + c * lx + s * lz, ly, centre_xz[1] - s * lx + c * lz))
    # Corner k has local x, y, z = bits 0, 1, 2 of k. Faces in cyclic order, then wound outward.
    quads = [(0, 2, 6, 4), (1, 3, 7, 5),   # -x, +x
             (2, 3, 7, 6), (0, 1, 5, 4),   # top (+y), bottom (-y)
             (0, 1, 3, 2), (4, 5, 7, 6)]   # -z, +z
    if not bottom:
        quads.remove((0, 1, 5, 4))
    centre = (centre_xz[0], y0 + sy / 2, centre_xz[1])
    tris = []
    for q in quads:
        qc = scale(add(add(pos[q[0]], pos[q[1]]), add(pos[q[2]], pos[q[3]])), 0.25)
        if dot(tri_normal(pos, (q[0], q[1], q[2])), sub(qc, centre)) < 0:
            q = (q[0], q[3], q[2], q[1])
        t0, t1 = (q[0], q[1], q[2]), (q[0], q[2], q[3])
        for t in (t0, t1):
            assert dot(tri_normal(pos, t), sub(qc, centre)) > 0, "box face not outward"
        tris += [t0, t1]
    return pos, tris


def quad(points):
    """A planar quad given counter-clockwise seen from its front: 2 triangles."""
    return list(points), [(0, 1, 2), (0, 2, 3)]


def tri_normal(pos, t):
    return cross(sub(pos[t[1]], pos[t[0]]), sub(pos[t[2]], pos[t[0]]))


def check_closed(pos, tris, what):
    """Watertight and consistently wound (each edge used once in each direction),
    with positive volume (outward normals). Returns (edges, volume)."""
    directed = set()
    for t in tris:
        for e in ((t[0], t[1]), (t[1], t[2]), (t[2], t[0])):
            if e in directed:
                raise SystemExit("%s: directed edge %s used twice: inconsistent winding" % (what, e))
            directed.add(e)
    for a, b in directed:
        if (b, a) not in directed:
            raise SystemExit("%s: edge %s has no opposite: not watertight" % (what, (a, b)))
    volume = sum(dot(pos[a], cross(pos[b], pos[c])) for a, b, c in tris) / 6.0
    if volume <= 0:
        raise SystemExit("%s: volume %g <= 0: faces point inward" % (what, volume))
    return len(directed) // 2, volume


def check_vertex_normals(pos, normals, tris, what):
    """Every face agrees with its three vertex normals (same side)."""
    for t in tris:
        ng = tri_normal(pos, t)
        if any(dot(ng, normals[i]) <= 0 for i in t):
            raise SystemExit("%s: face %s disagrees with its vertex normals" % (what, t))


def min_y(pos):
    return min(p[1] for p in pos)


# ---------------------------------------------------------------- writers


class Obj:
    """One OBJ object: name, material, positions, triangles, optional vertex normals."""

    def __init__(self, name, material, pos, tris, normals=None):
        self.name, self.material, self.pos, self.tris, self.normals = name, material, pos, tris, normals


def obj_text(objects, header, mtllib=None, v_base=0, vn_base=0):
    """OBJ text; indices are absolute, starting after v_base positions and vn_base normals
    already in the file (for appending to an existing OBJ)."""
    lines = ["# " + h if h else "#" for h in header]
    if mtllib:
        lines.append("mtllib " + mtllib)
    vb, nb = v_base, vn_base
    for o in objects:
        lines += ["", "o " + o.name]
        if mtllib:
            lines.append("usemtl " + o.material)
        lines += ["v %s %s %s" % tuple(fmt(c) for c in p) for p in o.pos]
        if o.normals is not None:
            lines += ["vn %s %s %s" % tuple(fmt(c) for c in n) for n in o.normals]
            lines += ["f %d//%d %d//%d %d//%d" % (vb + a + 1, nb + a + 1, vb + b + 1, nb + b + 1, vb + c + 1, nb + c + 1)
                      for a, b, c in o.tris]
            nb += len(o.normals)
        else:
            lines += ["f %d %d %d" % (vb + a + 1, vb + b + 1, vb + c + 1) for a, b, c in o.tris]
        vb += len(o.pos)
    return "\n".join(lines) + "\n"


def write(path, text):
    os.makedirs(os.path.dirname(path), exist_ok=True)
    with open(path, "w", newline="\n") as f:
        f.write(text)


def mtl_text(materials, header):
    """materials: [(name, [(statement, value-or-tuple), ...]), ...]"""
    lines = ["# " + h if h else "#" for h in header]
    for name, statements in materials:
        lines += ["", "newmtl " + name]
        for key, value in statements:
            if isinstance(value, (tuple, list)):
                value = " ".join(fmt(c) for c in value)
            elif isinstance(value, float):
                value = fmt(value)
            lines.append("%s %s" % (key, value))
    return "\n".join(lines) + "\n"


def load_module(path, name):
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


# ---------------------------------------------------------------- the scene

SPHERE_R = 90.0
SPHERE_N = 24          # 20 * 24^2 = 11,520 triangles
SPHERE_GAP = 0.1       # centre y = R + gap: the sphere floats 0.1 above the floor
MIRROR_KS = 0.95
GLASS_IOR = 1.5

TOML = """# cornell-glass: the Cornell box of ../cornell-box with the tall block an ideal mirror
# (illum 3, Ks %(ks)s) and the short block replaced by a glass sphere (illum 7, Ni %(ior)s,
# radius %(r)s, icosphere of %(nsph)d triangles with vertex normals). %(ntri)d triangles.
# Generated by generate.py. Mitsuba equivalent: cornell-glass.xml (max_depth = fastpt max-depth + 1).
# Camera from the Cornell data (as in ../cornell-box/cornell-box.toml).

[camera]
eye = [278, 273, -800]
look-at = [278, 273, -799]
up = [0, 1, 0]
fov = 39.3077

[render]
width = 512
height = 512
max-depth = 8
"""


def main():
    cb = load_module(os.path.join(HERE, "..", "cornell-box", "generate.py"), "cornell_box_generate")
    walls = {name: (mat, cb.oriented_quads(want, quads)) for name, mat, want, quads in cb.WALLS}
    objects = []
    for name in ("floor", "ceiling", "back_wall", "green_wall", "red_wall", "light", "tall_block"):
        mat, quads = walls[name]
        if name == "tall_block":
            mat = "mirror"
        pos, tris = [], []
        for q in quads:  # the same triangles as cornell-box.obj (fan 0-1-2, 0-2-3)
            tris += [(len(pos), len(pos) + 1, len(pos) + 2), (len(pos), len(pos) + 2, len(pos) + 3)]
            pos += q
        objects.append(Obj(name, mat, pos, tris))

    # Centre of the short block's footprint (mean of its four top corners).
    top = walls["short_block"][1][0]
    cx, cz = sum(p[0] for p in top) / 4, sum(p[2] for p in top) / 4
    centre = (cx, SPHERE_R + SPHERE_GAP, cz)
    spos, snrm, stris = sphere(centre, SPHERE_R, SPHERE_N)
    edges, volume = check_closed(spos, stris, "glass sphere")
    check_vertex_normals(spos, snrm, stris, "glass sphere")
    assert min_y(spos) > 0.0
    objects.append(Obj("glass_sphere", "glass", spos, stris, snrm))

    # Clearance from the tall block (footprint edges) and the walls.
    tall_top = walls["tall_block"][1][0]
    def seg_dist(p, a, b):
        ab, ap = (b[0] - a[0], b[2] - a[2]), (p[0] - a[0], p[2] - a[2])
        t = max(0.0, min(1.0, (ap[0] * ab[0] + ap[1] * ab[1]) / (ab[0] ** 2 + ab[1] ** 2)))
        return math.hypot(ap[0] - t * ab[0], ap[1] - t * ab[1])
    gap_tall = min(seg_dist(centre, tall_top[i], tall_top[(i + 1) % 4]) for i in range(4)) - SPHERE_R
    assert gap_tall > 10 and cx - SPHERE_R > 10, (gap_tall, cx)

    materials = []
    for name, kd, ke in cb.MATERIALS:
        st = [("Kd", kd)]
        if ke:
            st.append(("Ke", ke))
        materials.append((name, st))
    materials.append(("mirror", [("illum", 3), ("Kd", (0.0, 0.0, 0.0)), ("Ks", (MIRROR_KS,) * 3)]))
    materials.append(("glass", [("illum", 7), ("Kd", (0.0, 0.0, 0.0)), ("Ks", (1.0, 1.0, 1.0)),
                                ("Tf", (1.0, 1.0, 1.0)), ("Ni", GLASS_IOR)]))
    ntri = sum(len(o.tris) for o in objects)
    header = ["cornell-glass: Cornell box (published geometry, light lowered to y = 548.7), tall block",
              "an ideal mirror, short block replaced by a glass sphere (radius %g, centre %s %s %s)."
              % (SPHERE_R, fmt(centre[0]), fmt(centre[1]), fmt(centre[2])),
              "Generated by generate.py. Triangles wound CCW seen from their front side: walls face the",
              "interior, the light faces down, block and sphere faces point outward. %d triangles." % ntri]
    write(os.path.join(HERE, "cornell-glass.obj"), obj_text(objects, header, "cornell-glass.mtl"))
    write(os.path.join(HERE, "cornell-glass.mtl"), mtl_text(materials, [
        "cornell-glass materials: RGB values of Mitsuba 3's Cornell box; Kd = Lambertian albedo,",
        "Ke = emitted radiance (front side only); illum 3 + Ks (Kd 0) = ideal mirror of",
        "reflectance Ks; illum 7 = smooth dielectric of IOR Ni (Ks, Tf 1 = no tint).",
        "Generated by generate.py."]))
    write(os.path.join(HERE, "cornell-glass.toml"), TOML % dict(
        ks=fmt(MIRROR_KS), ior=fmt(GLASS_IOR), r=fmt(SPHERE_R), nsph=len(stris), ntri=ntri))
    # Mitsuba's OBJ loader ignores o/usemtl: one OBJ per material.
    for mat in [m for m, _ in materials]:
        objs = [o for o in objects if o.material == mat]
        write(os.path.join(HERE, "mitsuba", "cornell-glass-%s.obj" % mat), obj_text(
            objs, ["Generated by ../generate.py: the '%s' triangles of cornell-glass.obj, for Mitsuba." % mat]))
    print("cornell-glass.obj: %d triangles (glass sphere %d: watertight, %d edges, volume %.6g = %.4f of the"
          " ideal sphere, vertex normals agree)" % (ntri, len(stris), edges, volume,
                                                     volume / (4 / 3 * math.pi * SPHERE_R ** 3)))
    print("sphere centre (%s, %s, %s), radius %g, lowest vertex y = %.4f; clearance to the tall block %.1f,"
          " to the green wall %.1f" % (fmt(centre[0]), fmt(centre[1]), fmt(centre[2]), SPHERE_R, min_y(spos),
                                       gap_tall, cx - SPHERE_R))


if __name__ == "__main__":
    main()
