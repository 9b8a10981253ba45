"""Cost of the output layer for a cloud of M material points (and M/4 nodes).

Usage: python benchmarks/output_io.py [M]   (default 100000).  Fields: the standard
material-point set (mass, volume, failed, von Mises, plastic strain, temperature, velocity,
fragment id); smooth fields, as in a simulation, so compression ratios are representative.
"""

import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from pyotm.output import (FrameWriter, load_checkpoint, material_point_fields, save_checkpoint,
                          write_material_points)
from pyotm.output.render import render_points_png
from pyotm.state import MaterialPoints, Nodes


def best_of(n, f):
    times = []
    for _ in range(n):
        t = time.perf_counter()
        f()
        times.append(time.perf_counter() - t)
    return min(times)


def main(m: int) -> None:
    rng = np.random.default_rng(0)
    x = rng.random((m, 3))
    mp = MaterialPoints.undeformed(x, np.full(m, 1e-9), 7900.0, 1e-3)
    mp.stress = np.einsum("p,ij->pij", 1e8 * np.sin(6 * x[:, 0]), np.eye(3) + 0.1)
    mp.internal = {"plastic_strain": x[:, 1] ** 2, "temperature": 300 + 50 * x[:, 2]}
    fields = material_point_fields(mp, velocity=np.c_[x[:, 2], -x[:, 1], 0 * x[:, 0]] * 100,
                                   fragment_id=(x[:, 0] * 10).astype(np.int32))
    nodes = Nodes.at_rest(rng.random((m // 4, 3)))
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        raw = sum(np.asarray(v).nbytes for v in fields.values()) + x.nbytes
        print(f"M = {m}, raw point data {raw / 1e6:.1f} MB")
        for c in ("zlib", "lz4"):
            s = best_of(3, lambda c=c: write_material_points(tmp / f"{c}.vtu", mp, fields,
                                                             compressor=c))
            size = (tmp / f"{c}.vtu").stat().st_size
            print(f"vtu {c:5s}: {s:.3f} s, {size / 1e6:.1f} MB")
        frames = FrameWriter(tmp, "cap")
        s = best_of(3, lambda: frames.write(0.0, mp, fields, nodes))
        print(f"FrameWriter.write (points + nodes + .pvd): {s:.3f} s")
        path = tmp / "checkpoint.npz"
        s = best_of(3, lambda: save_checkpoint(path, nodes=nodes, material_points=mp, time=0.0,
                                               step=0, extra={}))
        print(f"save_checkpoint: {s:.3f} s, {path.stat().st_size / 1e6:.1f} MB")
        s = best_of(3, lambda: load_checkpoint(path))
        print(f"load_checkpoint: {s:.3f} s")
        s = best_of(2, lambda: render_points_png(tmp / "r.png", x, fields["fragment_id"],
                                                 radius=0.004))
        print(f"render_points_png 1024x768: {s:.3f} s")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 100_000)
