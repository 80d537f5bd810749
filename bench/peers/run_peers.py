#!/usr/bin/env python3
"""Orchestrates the peer benchmark (see run_peers.sh for how to run it).

Every (model, engine) pair runs in its own child process: one warm-up frame
pair, then REPS timed ones, the child printing its median as JSON. The
parent reaps each child with os.wait4(), whose rusage.ru_maxrss is that
child's peak resident set (Linux: KiB), so the memory column is the engine's
whole process (weights, activations, runtime) and nothing else.

Engines:
  shutterscope     bench/peers/ss_raft_time (our engine, fixture random weights)
  pytorch          Debian torch + torchvision raft_* (system BLAS as configured)
  pytorch+openblas the same with LD_LIBRARY_PATH=/usr/lib/x86_64-linux-gnu/openblas-pthread
                   (libopenblas0-pthread), checked in the child's /proc/self/maps
  onnxruntime      onnxruntime-node CPU EP on torchvision's RAFT exported at opset 16
"""
import argparse
import datetime
import json
import os
import platform
import selectors
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
TORCH_PY = "/usr/bin/python3"
OPENBLAS_DIR = "/usr/lib/x86_64-linux-gnu/openblas-pthread"


def measure(cmd, env=None, timeout=None):
    """One child process: (result dict or None, peak RSS MiB or None, error text)."""
    with open(os.devnull, "rb") as devnull:
        rd, wr = os.pipe()
        erd, ewr = os.pipe()
        pid = os.fork()
        if pid == 0:  # child
            os.dup2(devnull.fileno(), 0)
            os.dup2(wr, 1)
            os.dup2(ewr, 2)
            os.close(rd)
            os.close(erd)
            try:
                os.execvpe(cmd[0], cmd, env if env is not None else os.environ)
            finally:
                os._exit(127)
    os.close(wr)
    os.close(ewr)
    deadline = time.monotonic() + timeout if timeout else None
    out, err = b"", b""
    sel = selectors.DefaultSelector()
    sel.register(rd, selectors.EVENT_READ)
    sel.register(erd, selectors.EVENT_READ)
    open_fds = 2
    killed = False
    while open_fds:
        wait = None if deadline is None else max(0.0, deadline - time.monotonic())
        events = sel.select(wait)
        if not events and deadline is not None and time.monotonic() >= deadline:
            os.kill(pid, 9)
            killed = True
            break
        for key, _ in events:
            chunk = os.read(key.fd, 65536)
            if not chunk:
                sel.unregister(key.fd)
                open_fds -= 1
            elif key.fd == rd:
                out += chunk
            else:
                err += chunk
    _, status, ru = os.wait4(pid, 0)
    os.close(rd)
    os.close(erd)
    rss_mib = ru.ru_maxrss / 1024.0
    if killed:
        return None, rss_mib, "timed out after %d s" % timeout
    code = os.waitstatus_to_exitcode(status)
    result = None
    for line in out.decode(errors="replace").splitlines()[::-1]:
        line = line.strip()
        if line.startswith("{"):
            try:
                result = json.loads(line)
                break
            except ValueError:
                pass
    if code != 0 or result is None:
        tail = err.decode(errors="replace").strip().splitlines()[-3:]
        return None, rss_mib, "exit %d: %s" % (code, " | ".join(tail))
    return result, rss_mib, ""


def write_pair(path, h, w):
    """Both frames as raw uint8 (2, h, w, 3): the texture ss_raft_time makes,
    second frame shifted by (3, 2) px. Every engine reads this file."""
    import numpy as np
    y, x = np.mgrid[0:h, 0:w].astype(np.float64)
    frames = []
    for dx, dy in ((0, 0), (3, 2)):
        X, Y = x - dx, y - dy
        frames.append(np.stack([128 + 60 * np.sin(0.07 * X + 0.5 * c) * np.cos(0.05 * Y) +
                                40 * np.sin(0.013 * X * Y / 50) for c in range(3)], axis=-1))
    pair = np.clip(np.stack(frames), 0, 255).astype(np.uint8)  # (2, h, w, 3)
    tmp = path + ".tmp"
    pair.tofile(tmp)
    os.replace(tmp, path)


def blas_of(libs):
    """Short name of the BLAS a torch child mapped."""
    names = [l for l in libs if "blas" in os.path.basename(l) or "lapack" in os.path.basename(l)]
    real = sorted({os.path.realpath(l) for l in names})
    # parent folder + file: blas/ is Debian's reference BLAS, openblas-pthread/ OpenBLAS
    return ", ".join("/".join(r.split("/")[-2:]) for r in real) if real else "none mapped"


def main():
    ap = argparse.ArgumentParser(description="shutterscope vs PyTorch vs ONNX Runtime, RAFT end to end")
    ap.add_argument("--height", type=int, default=440)
    ap.add_argument("--width", type=int, default=1024)
    ap.add_argument("--iters", type=int, default=12)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--models", default="small,large")
    ap.add_argument("--engines", default="shutterscope,pytorch,pytorch+openblas,onnxruntime")
    ap.add_argument("--ss-bin", required=True, help="the compiled ss_raft_time driver")
    ap.add_argument("--cache", required=True, help="folder for the exported .onnx files")
    ap.add_argument("--timeout", type=int, default=3600, help="seconds per child process")
    ap.add_argument("--json-out", help="also write every raw result here")
    a = ap.parse_args()
    models = a.models.split(",")
    engines = a.engines.split(",")
    os.makedirs(a.cache, exist_ok=True)
    size = "%dx%d" % (a.height, a.width)
    pair = os.path.join(a.cache, "pair_%s.u8" % size)
    write_pair(pair, a.height, a.width)

    base_env = dict(os.environ)
    base_env["OMP_NUM_THREADS"] = str(a.threads)
    # libgomp's spinning wait steals the other core on a shared machine; the
    # same passive policy for every OpenMP engine keeps the comparison fair.
    base_env.setdefault("OMP_WAIT_POLICY", "passive")
    print("# peers: %s, %d iterations, %d threads, median of %d after 1 warm-up, %s UTC, host %s" %
          (size, a.iters, a.threads, a.reps, datetime.datetime.utcnow().strftime("%Y-%m-%d %H:%M"),
           platform.node()), flush=True)
    print("# OMP_WAIT_POLICY=%s; load average before: %s" %
          (base_env["OMP_WAIT_POLICY"], " ".join("%.1f" % x for x in os.getloadavg())), flush=True)

    rows, raw = [], []
    for m in models:
        onnx = os.path.join(a.cache, "raft_%s_%s_it%d_op16.onnx" % (m, size, a.iters))
        weights = os.path.join(ROOT, "tests", "data", "raft_%s_random_weights.h5" % m)
        for e in engines:
            env = dict(base_env)
            if e == "shutterscope":
                cmd = [a.ss_bin, weights, str(a.height), str(a.width), str(a.iters), str(a.threads), str(a.reps),
                       "auto", pair]
            elif e in ("pytorch", "pytorch+openblas"):
                cmd = [TORCH_PY, os.path.join(HERE, "torch_time.py"), "--model", m, "--height", str(a.height),
                       "--width", str(a.width), "--iters", str(a.iters), "--threads", str(a.threads),
                       "--reps", str(a.reps), "--input", pair]
                if e == "pytorch+openblas":
                    if not os.path.exists(os.path.join(OPENBLAS_DIR, "libblas.so.3")):
                        rows.append((m, e, None, None, "no %s (apt-get install libopenblas0-pthread)" % OPENBLAS_DIR))
                        continue
                    env["LD_LIBRARY_PATH"] = OPENBLAS_DIR + (":" + env["LD_LIBRARY_PATH"]
                                                             if env.get("LD_LIBRARY_PATH") else "")
                    env["OPENBLAS_NUM_THREADS"] = str(a.threads)
            elif e == "onnxruntime":
                if not os.path.exists(os.path.join(HERE, "node_modules", "onnxruntime-node")):
                    rows.append((m, e, None, None, "onnxruntime-node not installed (see run_peers.sh)"))
                    continue
                if not os.path.exists(onnx):
                    print("# exporting %s (not timed)" % onnx, flush=True)
                    res, _, why = measure([TORCH_PY, os.path.join(HERE, "export_onnx.py"), "--model", m,
                                           "--height", str(a.height), "--width", str(a.width),
                                           "--iters", str(a.iters), "--out", onnx], env, a.timeout)
                    if not os.path.exists(onnx):
                        rows.append((m, e, None, None, "ONNX export failed: " + why))
                        continue
                cmd = ["node", os.path.join(HERE, "ort_time.js"), onnx, str(a.height), str(a.width),
                       str(a.threads), str(a.reps), pair]
            else:
                sys.exit("unknown engine " + e)
            res, rss, why = measure(cmd, env, a.timeout)
            note = why
            if res is not None:
                if "libs" in res:
                    note = "BLAS: " + blas_of(res["libs"])
                elif "arena_mib" in res:
                    note = "arena %.0f MiB, corr %s" % (res["arena_mib"], res["corr"])
                elif "ort" in res:
                    note = "onnxruntime-node %s" % res["ort"]
                    # Same torchvision weights (seed 0) and the same frames as the
                    # PyTorch peer: their flows must agree, or the export is wrong.
                    ref = next((r for r in raw if r["model_variant"] == m and r["engine_name"] == "pytorch"), None)
                    if ref is not None and "flow_mean_abs" in res:
                        note += "; mean abs flow %.5g vs PyTorch %.5g" % (res["flow_mean_abs"], ref["flow_mean_abs"])
                res.update({"model_variant": m, "engine_name": e, "peak_rss_mib": rss})
                raw.append(res)
            rows.append((m, e, res["median_s"] if res else None, rss, note))
            r = rows[-1]
            print("# %-6s %-17s %s  peak RSS %s  %s" % (m, e, "%.3f s" % r[2] if r[2] is not None else "-",
                                                       "%.0f MiB" % r[3] if r[3] is not None else "-", r[4]),
                  flush=True)

    print()
    print("| model | engine | median [s] | peak RSS [MiB] | time / shutterscope | RSS / shutterscope | notes |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for m in models:
        ss = next((r for r in rows if r[0] == m and r[1] == "shutterscope" and r[2] is not None), None)
        for r in (r for r in rows if r[0] == m):
            t = "%.3f" % r[2] if r[2] is not None else "-"
            rss = "%.0f" % r[3] if r[3] is not None and r[2] is not None else "-"
            tr = "%.1fx" % (r[2] / ss[2]) if ss and r[2] is not None else "-"
            mr = "%.1fx" % (r[3] / ss[3]) if ss and r[2] is not None and r[3] else "-"
            print("| raft-%s | %s | %s | %s | %s | %s | %s |" % (m, r[1], t, rss, tr, mr, r[4]))
    print("\n# load average after: %s" % " ".join("%.1f" % x for x in os.getloadavg()))
    if a.json_out:
        tmp = a.json_out + ".tmp"
        with open(tmp, "w") as f:
            json.dump(raw, f, indent=1)
        os.replace(tmp, a.json_out)


if __name__ == "__main__":
    main()
