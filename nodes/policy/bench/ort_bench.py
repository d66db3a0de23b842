"""onnxruntime side of `rpl-policy-bench`: runs a model on given inputs with one thread, times
it, and writes its outputs so the Rust side can compare them with tract's.

Usage: python ort_bench.py MODEL.onnx MANIFEST.json ITERS
MANIFEST: {"inputs": [{"name", "shape", "file"}], "out_dir": DIR}; files are raw little-endian f32.
Prints one JSON line: {"p50_us", "p99_us", "outputs": [{"name", "file"}], "onnxruntime": version}.
"""

import json
import sys
import time
from pathlib import Path

import numpy as np
import onnxruntime as ort

model, manifest, iters = sys.argv[1], json.loads(Path(sys.argv[2]).read_text()), int(sys.argv[3])
opts = ort.SessionOptions()
opts.intra_op_num_threads = 1
opts.inter_op_num_threads = 1
opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
sess = ort.InferenceSession(model, opts, providers=["CPUExecutionProvider"])
feed = {i["name"]: np.fromfile(i["file"], dtype="<f4").reshape(i["shape"]) for i in manifest["inputs"]}
names = [o.name for o in sess.get_outputs()]
outs = sess.run(names, feed)
for _ in range(50):
    sess.run(names, feed)
times = []
for _ in range(iters):
    t0 = time.perf_counter()
    sess.run(names, feed)
    times.append((time.perf_counter() - t0) * 1e6)
times.sort()
out_dir = Path(manifest["out_dir"])
written = []
for n, o in zip(names, outs):
    f = out_dir / f"ort_{n}.bin"
    np.asarray(o, dtype="<f4").tofile(f)
    written.append({"name": n, "file": str(f)})
print(json.dumps({"p50_us": times[len(times) // 2], "p99_us": times[int(len(times) * 0.99)],
                  "outputs": written, "onnxruntime": ort.__version__}))
