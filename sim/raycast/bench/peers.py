"""Other ray casters on exactly the rays `rpl-depth-bench` casts, for its table.

Reads a depth scene `.npz` (the format `rpl-depth-bench --export` writes; see the README: depth
benchmark) and renders it with
- NVIDIA Warp on CPU (`warp-lang`): one fused kernel per frame over (env, camera, pixel) with
  `wp.mesh_query_ray`, bodies first in their local frames with the closest hit as the bound, then
  the terrain (the paper's Alg. 1, as its own implementation does it);
- Embree (`embreex`): per body, all rays moved into the body frame and intersected with tfar =
  the closest hit so far, then the terrain.

Usage: python peers.py scene.npz frames out_dir
Prints one JSON line per engine: {"engine", "ms_per_frame" (wall), "cpu_ms_per_frame" (all
threads), "rays", "depth"} where "depth" is the .npy written ([N, C, H, W] float32, far where
nothing is hit); or {"engine", "error"} when an engine is missing.
"""

import json
import os
import sys
import time
from pathlib import Path

import numpy as np


def rays(s):
    """World-frame ray origins [N, C, 3] and directions [N, C, H, W, 3] with camera z = 1."""
    h, w = int(s["height"]), int(s["width"])
    K = s["K"].astype(np.float64)
    u, v = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
    cam = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)], -1)
    d = np.einsum("ncij,hwj->nchwi", s["cam_rot"].astype(np.float64), cam)
    return s["cam_pos"].astype(np.float64), d


def bodies(s):
    vo, fo = s["body_vert_offsets"], s["body_face_offsets"]
    for b in range(len(s["body_names"])):
        yield s["body_vertices"][vo[b]:vo[b + 1]], s["body_faces"][fo[b]:fo[b + 1]]


def embree(s, frames):
    from embreex import rtcore_scene
    from embreex.mesh_construction import TriangleMesh

    def scene(v, f):
        sc = rtcore_scene.EmbreeScene()
        TriangleMesh(sc, v.astype(np.float32)[f])
        return sc

    terrain = scene(s["terrain_vertices"], s["terrain_faces"])
    meshes = [scene(v, f) for v, f in bodies(s)]
    o, d = rays(s)
    n, c, h, w, _ = d.shape
    far = float(s["d_max"])
    t0, c0 = time.perf_counter(), time.process_time()
    for _ in range(frames):
        best = np.full((n, c, h * w), far)
        for e in range(n):
            for b, m in enumerate(meshes):
                R, t = s["body_rot"][e, b].astype(np.float64), s["body_pos"][e, b].astype(np.float64)
                for k in range(c):
                    ol = np.broadcast_to((o[e, k] - t) @ R, (h * w, 3))
                    dl = d[e, k].reshape(-1, 3) @ R
                    res = m.run(ol.astype(np.float32), dl.astype(np.float32), output=1,
                                dists=best[e, k].astype(np.float32))
                    hit = res["geomID"] >= 0
                    best[e, k][hit] = np.minimum(best[e, k][hit], res["tfar"][hit])
            for k in range(c):
                oo = np.broadcast_to(o[e, k], (h * w, 3)).astype(np.float32)
                res = terrain.run(oo, d[e, k].reshape(-1, 3).astype(np.float32), output=1,
                                  dists=best[e, k].astype(np.float32))
                hit = res["geomID"] >= 0
                best[e, k][hit] = np.minimum(best[e, k][hit], res["tfar"][hit])
    ms = (time.perf_counter() - t0) * 1e3 / frames
    cpu = (time.process_time() - c0) * 1e3 / frames
    return ms, cpu, best.reshape(n, c, h, w).astype(np.float32)


def warp(s, frames):
    import warp as wp

    wp.config.quiet = True
    wp.init()
    dev = "cpu"
    mk = lambda v, f: wp.Mesh(points=wp.array(v.astype(np.float32), dtype=wp.vec3, device=dev),
                              indices=wp.array(f.astype(np.int32).ravel(), dtype=int, device=dev))
    terrain = mk(s["terrain_vertices"], s["terrain_faces"])
    meshes = [mk(v, f) for v, f in bodies(s)]
    ids = wp.array(np.array([m.id for m in meshes], dtype=np.uint64), dtype=wp.uint64, device=dev)
    n, c = s["cam_pos"].shape[:2]
    h, w = int(s["height"]), int(s["width"])
    K = s["K"]
    nb = len(meshes)

    @wp.kernel
    def render(terrain: wp.uint64, ids: wp.array(dtype=wp.uint64), nb: int,
               body_pos: wp.array(dtype=wp.vec3, ndim=2), body_rot: wp.array(dtype=wp.mat33, ndim=2),
               cam_pos: wp.array(dtype=wp.vec3, ndim=2), cam_rot: wp.array(dtype=wp.mat33, ndim=2),
               fx: float, fy: float, cx: float, cy: float, far: float,
               out: wp.array(dtype=float, ndim=4)):
        e, k, y, x = wp.tid()
        dc = wp.vec3((float(x) + 0.5 - cx) / fx, (float(y) + 0.5 - cy) / fy, 1.0)
        o = cam_pos[e, k]
        d = cam_rot[e, k] * dc
        best = far
        for b in range(nb):
            R = body_rot[e, b]
            ol = wp.transpose(R) * (o - body_pos[e, b])
            dl = wp.transpose(R) * d
            q = wp.mesh_query_ray(ids[b], ol, dl, best)
            if q.result:
                best = wp.min(best, q.t)
        q = wp.mesh_query_ray(terrain, o, d, best)
        if q.result:
            best = wp.min(best, q.t)
        out[e, k, y, x] = best

    arr = lambda a, t: wp.array(a.astype(np.float32), dtype=t, device=dev)
    args = [terrain.id, ids, nb, arr(s["body_pos"], wp.vec3), arr(s["body_rot"], wp.mat33),
            arr(s["cam_pos"], wp.vec3), arr(s["cam_rot"], wp.mat33),
            float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2]), float(s["d_max"])]
    out = wp.zeros((n, c, h, w), dtype=float, device=dev)
    wp.launch(render, dim=(n, c, h, w), inputs=args + [out], device=dev)  # compile
    t0, c0 = time.perf_counter(), time.process_time()
    for _ in range(frames):
        wp.launch(render, dim=(n, c, h, w), inputs=args + [out], device=dev)
    wp.synchronize()
    ms = (time.perf_counter() - t0) * 1e3 / frames
    cpu = (time.process_time() - c0) * 1e3 / frames
    return ms, cpu, out.numpy()


def main():
    scene, frames, out_dir = sys.argv[1], int(sys.argv[2]), Path(sys.argv[3])
    s = dict(np.load(scene))
    n, c = s["cam_pos"].shape[:2]
    rays_per_frame = n * c * int(s["height"]) * int(s["width"])
    for name, fn in [("warp-cpu", warp), ("embree", embree)]:
        try:
            ms, cpu, depth = fn(s, frames)
        except Exception as e:  # the engine is not installed or failed: say so, go on
            print(json.dumps({"engine": name, "error": f"{type(e).__name__}: {e}"}), flush=True)
            continue
        path = out_dir / f"{name}.npy"
        np.save(path, depth.astype(np.float32))
        print(json.dumps({"engine": name, "ms_per_frame": ms, "cpu_ms_per_frame": cpu,
                          "rays": rays_per_frame, "depth": str(path)}), flush=True)


if __name__ == "__main__":
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    main()
