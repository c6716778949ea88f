#!/usr/bin/env python3
"""Generate the displaced-sphere scene (deterministic, Python 3 stdlib only).

A geodesic icosphere (each icosahedron edge split into N segments: 20*N^2
triangles, watertight, wound outward) displaced along the radius by smooth noise
(a sum of 24 fixed random plane waves, scaled to +-5% of the radius), with
per-vertex normals of the displaced surface (area-weighted face normals). It
stands on the floor of an open-front, Cornell-like box (floor, ceiling, back
wall, red and green side walls, all facing inward) lit by an emissive quad just
below the ceiling (facing down).

    python3 generate.py                      # N = 72: 103,692 triangles
    python3 generate.py --subdiv 256 -o /tmp/ds/displaced-sphere-1m.obj   # 1,310,732

Writes OUT.obj, plus OUT.mtl and OUT.toml with the same basename beside it, and the
Mitsuba 3 twin: OUT.xml and one OBJ per material in mitsuba/ beside it (Mitsuba's OBJ
loader ignores usemtl): the walls with face normals, the sphere with its vertex normals.
Box: x in [-1, 1], y in [0, 2], z in [-1, 1], open towards -z (the camera).
"""
import argparse
import math
import os
import random

R = 0.6                     # sphere radius
CENTRE_XZ = (0.0, 0.1)      # sphere centre x, z; y is chosen so that it rests on the floor
AMPLITUDE = 0.05            # displacement amplitude, fraction of R
SINK = 0.001                # how far the lowest point sits below the floor (no gap)
LIGHT_Y = 1.998
N_WAVES = 24
SEED = 20240601

MTL = """# displaced-sphere materials. Kd = Lambertian albedo, Ke = emitted radiance (front only).
# Wall and light colours are those of cornell-box.mtl.

newmtl white
Kd 0.885809 0.698859 0.666422

newmtl red
Kd 0.570068 0.0430135 0.0443706

newmtl green
Kd 0.105421 0.37798 0.076425

newmtl sphere
Kd 0.5 0.6 0.8

newmtl light
Kd 0 0 0
Ke 18.387 13.9873 6.75357
"""

TOML = """# Displaced icosphere (%(ntri)d triangles in all, smooth vertex normals) in an
# open-front Cornell-like box. Regenerate: python3 generate.py --subdiv %(n)d
# The camera reproduces the Cornell box framing (box front at z = -1).

[camera]
eye = [0, 1, -3.9]
look-at = [0, 1, 0]
up = [0, 1, 0]
fov = 39.3077

[render]
width = 512
height = 512
max-depth = 8
"""

# name, material, quad (CCW seen from the inside / from below for the light)
BOX = [
    ("floor", "white", [(-1, 0, -1), (-1, 0, 1), (1, 0, 1), (1, 0, -1)]),
    ("ceiling", "white", [(-1, 2, -1), (1, 2, -1), (1, 2, 1), (-1, 2, 1)]),
    ("back_wall", "white", [(-1, 0, 1), (-1, 2, 1), (1, 2, 1), (1, 0, 1)]),
    ("red_wall", "red", [(1, 0, -1), (1, 0, 1), (1, 2, 1), (1, 2, -1)]),
    ("green_wall", "green", [(-1, 0, -1), (-1, 2, -1), (-1, 2, 1), (-1, 0, 1)]),
    ("light", "light", [(-0.25, LIGHT_Y, -0.15), (0.25, LIGHT_Y, -0.15), (0.25, LIGHT_Y, 0.35), (-0.25, LIGHT_Y, 0.35)]),
]


def sub(a, b):
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


def cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def normalize(a):
    s = 1.0 / math.sqrt(dot(a, a))
    return (a[0] * s, a[1] * s, a[2] * s)


def icosahedron():
    t = (1.0 + math.sqrt(5.0)) / 2.0
    v = [(-1, t, 0), (1, t, 0), (-1, -t, 0), (1, -t, 0),
         (0, -1, t), (0, 1, t), (0, -1, -t), (0, 1, -t),
         (t, 0, -1), (t, 0, 1), (-t, 0, -1), (-t, 0, 1)]
    v = [normalize(p) for p in v]
    f = [(0, 11, 5), (0, 5, 1), (0, 1, 7), (0, 7, 10), (0, 10, 11),
         (1, 5, 9), (5, 11, 4), (11, 10, 2), (10, 7, 6), (7, 1, 8),
         (3, 9, 4), (3, 4, 2), (3, 2, 6), (3, 6, 8), (3, 8, 9),
         (4, 9, 5), (2, 4, 11), (6, 2, 10), (8, 6, 7), (9, 8, 1)]
    out = []
    for a, b, c in f:  # make every face CCW seen from outside
        n = cross(sub(v[b], v[a]), sub(v[c], v[a]))
        out.append((a, b, c) if dot(n, v[a]) > 0 else (a, c, b))
    return v, out


def geodesic_sphere(n):
    """Unit-sphere points and outward triangles; shared edges share vertices."""
    base, faces = icosahedron()
    index = {}
    points = []

    def vertex(weights):
        key = tuple(sorted((vid, w) for vid, w in weights if w))
        i = index.get(key)
        if i is None:
            p = [0.0, 0.0, 0.0]
            for vid, w in key:
                for k in range(3):
                    p[k] += w * base[vid][k]
            i = index[key] = len(points)
            points.append(normalize(p))
        return i

    tris = []
    for a, b, c in faces:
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


def noise_waves():
    rng = random.Random(SEED)  # random() is reproducible across Python versions
    waves = []
    for _ in range(N_WAVES):
        z = 2.0 * rng.random() - 1.0
        phi = 2.0 * math.pi * rng.random()
        s = math.sqrt(max(0.0, 1.0 - z * z))
        d = (s * math.cos(phi), s * math.sin(phi), z)
        freq = 4.0 + 12.0 * rng.random()       # radians per unit of the unit sphere
        phase = 2.0 * math.pi * rng.random()
        waves.append((d, freq, phase, 1.0 / freq))
    return waves


def build_sphere(n):
    points, tris = geodesic_sphere(n)
    waves = noise_waves()
    raw = []
    for p in points:
        raw.append(sum(a * math.sin(f * dot(d, p) + ph) for d, f, ph, a in waves))
    peak = max(abs(x) for x in raw)
    pos = []
    for p, h in zip(points, raw):
        r = R * (1.0 + AMPLITUDE * h / peak)
        pos.append((r * p[0], r * p[1], r * p[2]))
    lift = -min(p[1] for p in pos) - SINK
    cx, cz = CENTRE_XZ
    pos = [(p[0] + cx, p[1] + lift, p[2] + cz) for p in pos]
    centre = (cx, lift, cz)
    acc = [[0.0, 0.0, 0.0] for _ in pos]
    for t in tris:
        p0, p1, p2 = pos[t[0]], pos[t[1]], pos[t[2]]
        fn = cross(sub(p1, p0), sub(p2, p0))    # |fn| = 2 * area: area weighting
        for i in t:
            a = acc[i]
            a[0] += fn[0]
            a[1] += fn[1]
            a[2] += fn[2]
    normals = [normalize(a) for a in acc]
    return pos, normals, tris, centre


def check_sphere(pos, normals, tris, centre):
    """Closed 2-manifold, consistently wound outward; vertex normals agree."""
    edges = {}
    for t in tris:
        for k in range(3):
            e = (t[k], t[(k + 1) % 3])
            if e in edges:
                raise SystemExit("directed edge %s used twice: inconsistent winding" % (e,))
            edges[e] = True
    for a, b in edges:
        if (b, a) not in edges:
            raise SystemExit("edge %s has no opposite: not watertight" % ((a, b),))
    volume = 0.0
    bad_radial = bad_vn = 0
    for t in tris:
        p0, p1, p2 = pos[t[0]], pos[t[1]], pos[t[2]]
        q0, q1, q2 = sub(p0, centre), sub(p1, centre), sub(p2, centre)
        volume += dot(q0, cross(q1, q2)) / 6.0
        fn = cross(sub(p1, p0), sub(p2, p0))
        c = ((q0[0] + q1[0] + q2[0]) / 3, (q0[1] + q1[1] + q2[1]) / 3, (q0[2] + q1[2] + q2[2]) / 3)
        if dot(fn, c) <= 0:
            bad_radial += 1
        if min(dot(fn, normals[i]) for i in t) <= 0:
            bad_vn += 1
    expect = 4.0 / 3.0 * math.pi * R ** 3
    if not (0.9 * expect < volume < 1.1 * expect) or bad_radial or bad_vn:
        raise SystemExit("sphere check failed: volume %g (expected ~%g), %d inward faces, "
                         "%d faces disagreeing with vertex normals" % (volume, expect, bad_radial, bad_vn))
    return volume, expect, len(edges) // 2


XML = """<scene version="3.0.0">
    <!-- Mitsuba 3 twin of %(obj)s (same triangles, winding and vertex normals),
         generated by generate.py --subdiv %(n)d, which also writes the OBJs in mitsuba/
         (not in git: run it first). Run from this directory:
           mitsuba -m llvm_ad_rgb -Dspp=256 -Dseed=0 -o out.exr %(xml)s
         Mitsuba's max_depth counts segments: 9 = fastpt's max-depth 8. Its rr_depth counts
         vertices as fastpt's rr-depth does (roulette after the BSDF sample of vertex
         rr_depth and later ones, survival = max throughput channel, at most 0.95): 3. -->
    <default name="spp" value="16"/>
    <default name="max_depth" value="9"/>
    <default name="rr_depth" value="3"/>
    <default name="seed" value="0"/>
    <default name="res" value="512"/>
    <integrator type="path">
        <integer name="max_depth" value="$max_depth"/>
        <integer name="rr_depth" value="$rr_depth"/>
    </integrator>
    <sensor type="perspective">
        <float name="fov" value="39.3077"/>
        <string name="fov_axis" value="y"/>
        <transform name="to_world">
            <lookat origin="0, 1, -3.9" target="0, 1, 0" up="0, 1, 0"/>
        </transform>
        <sampler type="independent">
            <integer name="sample_count" value="$spp"/>
            <integer name="seed" value="$seed"/>
        </sampler>
        <film type="hdrfilm">
            <integer name="width" value="$res"/>
            <integer name="height" value="$res"/>
            <string name="pixel_format" value="rgb"/>
            <rfilter type="box"/>
        </film>
    </sensor>
%(shapes)s</scene>
"""


def mtl_values():
    """{material: (Kd, Ke or None)} from MTL."""
    out, name = {}, None
    for line in MTL.splitlines():
        w = line.split()
        if w and w[0] == "newmtl":
            name = w[1]
            out[name] = [None, None]
        elif w and w[0] in ("Kd", "Ke"):
            out[name][w[0] == "Ke"] = ", ".join(w[1:])
    return out


def write_mitsuba(base, n, pos, normals, tris):
    here = os.path.dirname(base)
    stem = os.path.basename(base)
    mdir = os.path.join(here, "mitsuba")
    os.makedirs(mdir, exist_ok=True)
    shapes = []
    for mat, (kd, ke) in mtl_values().items():
        path = os.path.join(mdir, "%s-%s.obj" % (stem, mat))
        with open(path, "w", newline="\n") as f:
            f.write("# Generated by ../generate.py: the '%s' triangles of %s.obj, for Mitsuba.\n" % (mat, stem))
            if mat == "sphere":
                f.write("".join("v %s %s %s\n" % (g(p[0]), g(p[1]), g(p[2])) for p in pos))
                f.write("".join("vn %s %s %s\n" % (g(v[0]), g(v[1]), g(v[2])) for v in normals))
                f.write("".join("f %d//%d %d//%d %d//%d\n" % (a + 1, a + 1, b + 1, b + 1, c + 1, c + 1) for a, b, c in tris))
            else:
                quads = [q for _, m, q in BOX if m == mat]
                for k, q in enumerate(quads):
                    f.write("".join("v %s %s %s\n" % tuple(g(c) for c in p) for p in q))
                    i = 4 * k + 1
                    f.write("f %d %d %d\nf %d %d %d\n" % (i, i + 1, i + 2, i, i + 2, i + 3))
        shape = ['    <shape type="obj">',
                 '        <string name="filename" value="mitsuba/%s"/>' % os.path.basename(path)]
        if mat != "sphere":
            shape.append('        <boolean name="face_normals" value="true"/>')
        shape += ['        <bsdf type="diffuse">',
                  '            <rgb name="reflectance" value="%s"/>' % kd,
                  '        </bsdf>']
        if ke:
            shape += ['        <emitter type="area">',
                      '            <rgb name="radiance" value="%s"/>' % ke,
                      '        </emitter>']
        shapes.append("\n".join(shape + ['    </shape>']))
    with open(base + ".xml", "w", newline="\n") as f:
        f.write(XML % {"obj": stem + ".obj", "xml": stem + ".xml", "n": n, "shapes": "\n".join(shapes) + "\n"})


def g(x):
    s = "%.6g" % x
    return "0" if s == "-0" else s


def main():
    ap = argparse.ArgumentParser(description="Generate the displaced-sphere scene.")
    ap.add_argument("--subdiv", type=int, default=72,
                    help="segments per icosahedron edge: 20*N^2 sphere triangles (default 72)")
    ap.add_argument("-o", "--output", default=os.path.join(os.path.dirname(os.path.abspath(__file__)),
                                                           "displaced-sphere.obj"))
    args = ap.parse_args()
    if args.subdiv < 1:
        ap.error("--subdiv must be >= 1")

    pos, normals, tris, centre = build_sphere(args.subdiv)
    volume, expect, nedges = check_sphere(pos, normals, tris, centre)

    out = os.path.abspath(args.output)
    base = os.path.splitext(out)[0]
    mtl_name = os.path.basename(base) + ".mtl"
    ntri = len(tris) + 2 * len(BOX)
    lines = ["# displaced-sphere: generated by generate.py --subdiv %d (%d triangles). Do not edit."
             % (args.subdiv, ntri),
             "mtllib " + mtl_name]
    nv = 0
    for k, (name, mat, q) in enumerate(BOX):
        fn = normalize(cross(sub(q[1], q[0]), sub(q[2], q[0])))
        lines += ["o " + name, "usemtl " + mat]
        lines += ["v %s %s %s" % tuple(g(c) for c in p) for p in q]
        lines.append("vn %s %s %s" % tuple(g(c) for c in fn))
        i, m = nv + 1, k + 1
        lines.append("f %d//%d %d//%d %d//%d" % (i, m, i + 1, m, i + 2, m))
        lines.append("f %d//%d %d//%d %d//%d" % (i, m, i + 2, m, i + 3, m))
        nv += 4
    os.makedirs(os.path.dirname(out), exist_ok=True)
    with open(out, "w", newline="\n") as f:
        f.write("\n".join(lines) + "\n")
        f.write("o sphere\nusemtl sphere\n")
        f.write("".join("v %s %s %s\n" % (g(p[0]), g(p[1]), g(p[2])) for p in pos))
        f.write("".join("vn %s %s %s\n" % (g(n[0]), g(n[1]), g(n[2])) for n in normals))
        vo, no = nv + 1, len(BOX) + 1
        f.write("".join("f %d//%d %d//%d %d//%d\n" % (a + vo, a + no, b + vo, b + no, c + vo, c + no)
                        for a, b, c in tris))
    with open(base + ".mtl", "w", newline="\n") as f:
        f.write(MTL)
    with open(base + ".toml", "w", newline="\n") as f:
        f.write(TOML % {"ntri": ntri, "n": args.subdiv})
    write_mitsuba(base, args.subdiv, pos, normals, tris)
    print("%s: %d triangles (sphere %d, box and light %d), %d vertices"
          % (out, ntri, len(tris), 2 * len(BOX), len(pos) + nv))
    print("sphere: watertight, %d edges each shared by 2 faces with opposite winding; "
          "outward (volume %.5g vs %.5g undisplaced); vertex normals agree with all faces"
          % (nedges, volume, expect))


if __name__ == "__main__":
    main()
