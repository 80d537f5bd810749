"""Trains the blur-length model (model.py) on rendered samples (render.py).

Two phases, both resumable, in one command:
  1. render: --shards shards of --shard-size samples, shard i from the
     generator seeded (seed, i), written atomically to <out>/shards/ by
     --workers processes; existing shards are kept, so a rerun renders only
     what is missing.
  2. train: fp32, or bf16 autocast with --bf16 (the loss stays fp32): bf16
     measured 6x SLOWER on an AVX2 CPU without avx512_bf16 and 2.4x (v2) /
     3.5x (v3) faster on one with it (see the training card; measure with
     --measure-step first), Adam, warm-up then
     cosine decay over --steps, batch --batch, random flips along and across
     (exact symmetries of a blur). Every --ckpt-every seconds and on
     SIGTERM/SIGINT <out>/ckpt.pt is written atomically; the same command
     continues from it. Every --val-every steps the held-out validation
     (bsds500-test photos, uniform blur at fixed lengths, plus motionless
     patches) is appended to <out>/log.jsonl and the model is exported to
     <out>/last.h5 (and <out>/best.h5 when its median error is the lowest),
     so an interrupted session always leaves an exportable file.

  /usr/bin/python3 weights-tools/blurlength/train.py --out build/blurlength-train
"""
import argparse
import json
import math
import os
import signal
import sys
import time
from multiprocessing import Pool

import numpy as np
import torch
import torch.nn.functional as F

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
import export  # noqa: E402
import model as M  # noqa: E402
import patches as PT  # noqa: E402
import render  # noqa: E402
import synth  # noqa: E402  (via render's path)

VAL_LENGTHS = [0.0, 1.0, 2.0, 3.0, 4.0, 6.0, 8.0, 12.0, 16.0]


def _render_shard(job):
    seed, i, n, path, soft_prob, across, x264_prob, x264_bpp = job
    import cv2
    cv2.setNumThreads(1)
    imgs = _render_shard.imgs
    p, L, c = render.render_samples([seed, i], n, imgs, soft_prob=soft_prob, across=across,
                                    x264_prob=x264_prob, x264_bpp=x264_bpp)
    tmp = path + ".tmp.npz"
    np.savez(tmp, x=p, L=L, contrast=c)
    os.replace(tmp, path)
    return i


def _init_worker(max_images):
    _render_shard.imgs = synth.load_images("train", limit=max_images)


def render_shards(args):
    d = os.path.join(args.out, "shards")
    os.makedirs(d, exist_ok=True)
    jobs = [(args.seed, i, args.shard_size, os.path.join(d, "shard_%04d.npz" % i), args.soft_prob,
             M.VARIANTS[args.variant][1], args.x264_prob,
             None if not args.x264_bpp else tuple(float(v) for v in args.x264_bpp.split(",")))
            for i in range(args.shards) if not os.path.exists(os.path.join(d, "shard_%04d.npz" % i))]
    if not jobs:
        return
    t = time.time()
    print("render: %d shards of %d samples with %d workers" % (len(jobs), args.shard_size, args.workers), flush=True)
    with Pool(args.workers, initializer=_init_worker, initargs=(args.max_images,)) as pool:
        for k, i in enumerate(pool.imap_unordered(_render_shard, jobs)):
            print("render: shard %d done (%d/%d, %.0f s)" % (i, k + 1, len(jobs), time.time() - t), flush=True)


def load_shards(args):
    d = os.path.join(args.out, "shards")
    xs, Ls = [], []
    for i in range(args.shards):
        z = np.load(os.path.join(d, "shard_%04d.npz" % i))
        if z["x"].shape[1] != M.VARIANTS[args.variant][1]:
            sys.exit("train: shard %d holds patches %d rows across; variant %s reads %d" % (
                i, z["x"].shape[1], args.variant, M.VARIANTS[args.variant][1]))
        xs.append(z["x"])
        Ls.append(z["L"])
    return np.concatenate(xs), np.concatenate(Ls)


def make_val(seed=4242, per_length=160, stills=512, max_images=0, across=PT.ACROSS):
    """Held-out samples: bsds500-test photos, uniform blur at VAL_LENGTHS
    (no direction jitter), plus motionless patches of the same photos."""
    imgs = synth.load_images("val", limit=max_images)
    rng = np.random.default_rng(seed)
    xs, Ls = [], []
    for L in VAL_LENGTHS:
        got = 0
        while got < per_length:
            rgb, centres = render.render_crop(rng, imgs, soft_prob=0.25, L=L, kind="uniform")
            p, l, _ = render.samples_from_crop(rng, rgb, centres, jitter_deg=0, across=across)
            xs.append(p)
            Ls.append(np.full(len(l), L, np.float32))
            got += len(l)
    return np.concatenate(xs).astype(np.float32), np.concatenate(Ls)


@torch.no_grad()
def evaluate(net, x, L):
    net.eval()
    es = []
    for i in range(0, len(x), 1024):
        e, _, _ = M.decode(net(torch.from_numpy(x[i:i + 1024])[:, None]))
        es.append(e.numpy())
    net.train()
    e = np.concatenate(es)
    out = {}
    for l in VAL_LENGTHS:
        m = L == l
        err = e[m] - l
        if l == 0:
            out["still_above_1px"] = float((e[m] > 1.0).mean())
            out["still_median"] = float(np.median(e[m]))
        else:
            out["L%g" % l] = {"med_abs": float(np.median(np.abs(err))), "med_signed": float(np.median(err)),
                              "within_0.5": float((np.abs(err) <= 0.5).mean())}
    out["worst_med_abs"] = max(v["med_abs"] for k, v in out.items() if k.startswith("L"))
    return out


def measure_step(args):
    """Median seconds per training step (batch --batch, random patches) in
    fp32 and in bf16 autocast: which one to train with on this CPU."""
    x = torch.randn(args.batch, 1, M.VARIANTS[args.variant][1], PT.ALONG)
    y = torch.randint(0, len(PT.BINS), (args.batch,))
    for bf16 in (False, True):
        net = M.BlurLengthNet(args.variant)
        opt = torch.optim.Adam(net.parameters(), lr=1e-3)
        ts = []
        for _ in range(12):
            t = time.time()
            with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
                logits = net(x)
            loss = F.cross_entropy(logits.float(), y)
            opt.zero_grad()
            loss.backward()
            opt.step()
            ts.append(time.time() - t)
        print("%s %s: %.3f s/step (median of 10 after 2 warm-up)" % (
            args.variant, "bf16" if bf16 else "fp32", float(np.median(ts[2:]))), flush=True)


def lr_at(args, step):
    if step < args.warmup:
        return args.lr * (step + 1) / args.warmup
    t = min(1.0, (step - args.warmup) / max(1, args.steps - args.warmup))
    return args.lr * (args.lr_min + (1 - args.lr_min) * 0.5 * (1 + math.cos(math.pi * t)))


def atomic_save(obj, path):
    torch.save(obj, path + ".tmp")
    os.replace(path + ".tmp", path)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default="build/blurlength-train")
    ap.add_argument("--variant", default="v2", choices=sorted(M.VARIANTS))
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--shards", type=int, default=30)
    ap.add_argument("--shard-size", type=int, default=8192)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--soft-prob", type=float, default=0.25)
    ap.add_argument("--x264-prob", type=float, default=0.0,
                    help="share of the crops of newly rendered shards that go through real H.264 (render.X264Clip)")
    ap.add_argument("--x264-bpp", metavar="LO,HI",
                    help="with --x264-prob: encode at a rate drawn log-uniformly from LO..HI bits per pixel per "
                         "frame (the ffmpeg tool's libx264), instead of OpenCV's default rate")
    ap.add_argument("--max-images", type=int, default=0, help="use only the first N photos (tests)")
    ap.add_argument("--steps", type=int, default=7000)
    ap.add_argument("--batch", type=int, default=256)
    ap.add_argument("--lr", type=float, default=2e-3)
    ap.add_argument("--lr-min", type=float, default=0.03, help="final rate, as a fraction of --lr")
    ap.add_argument("--warmup", type=int, default=200)
    ap.add_argument("--l1-weight", type=float, default=0.05, help="weight of |E[L] - L| beside the cross-entropy")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--ckpt-every", type=float, default=120.0, help="seconds")
    ap.add_argument("--val-every", type=int, default=500)
    ap.add_argument("--val-per-length", type=int, default=160)
    ap.add_argument("--render-only", action="store_true")
    ap.add_argument("--bf16", action="store_true", help="bf16 autocast for the network (loss in fp32)")
    ap.add_argument("--measure-step", action="store_true",
                    help="time fp32 and bf16 training steps of --variant on random patches, then exit")
    args = ap.parse_args()

    if args.measure_step:
        torch.set_num_threads(args.threads)
        measure_step(args)
        return
    os.makedirs(args.out, exist_ok=True)
    render_shards(args)
    if args.render_only:
        return
    torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    x_all, L_all = load_shards(args)
    print("train: %d samples" % len(x_all), flush=True)
    x_val, L_val = make_val(per_length=args.val_per_length, max_images=args.max_images,
                            across=M.VARIANTS[args.variant][1])
    net = M.BlurLengthNet(args.variant)
    opt = torch.optim.Adam(net.parameters(), lr=args.lr)
    ckpt = os.path.join(args.out, "ckpt.pt")
    step, best = 0, float("inf")
    if os.path.exists(ckpt):
        st = torch.load(ckpt)
        if st.get("args", {}).get("variant", "v2") != args.variant:
            sys.exit("train: %s holds variant %s, not --variant %s" % (ckpt, st["args"].get("variant", "v2"), args.variant))
        net.load_state_dict(st["model"])
        opt.load_state_dict(st["opt"])
        step, best = st["step"], st["best"]
        torch.set_rng_state(st["torch_rng"])
        print("train: resumed at step %d" % step, flush=True)
    stop = {"now": False}

    def on_signal(signum, frame):
        stop["now"] = True

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)

    def save():
        atomic_save({"model": net.state_dict(), "opt": opt.state_dict(), "step": step, "best": best,
                     "torch_rng": torch.get_rng_state(), "args": vars(args)}, ckpt)

    def validate():
        nonlocal best
        v = evaluate(net, x_val, L_val)
        v["step"] = step
        with open(os.path.join(args.out, "log.jsonl"), "a") as f:
            f.write(json.dumps(v) + "\n")
        meta = {"train_step": step, "val_metrics": json.dumps(v), "train_samples": int(len(x_all)),
                "train_args": json.dumps(vars(args))}
        export.export(net, os.path.join(args.out, "last.h5"), meta)
        if v["worst_med_abs"] < best:
            best = v["worst_med_abs"]
            export.export(net, os.path.join(args.out, "best.h5"), meta)
        print("val step %d: worst median |err| %.3f px, still>1px %.3f, %s" % (
            step, v["worst_med_abs"], v["still_above_1px"],
            " ".join("L%g:%.2f/%+.2f" % (l, v["L%g" % l]["med_abs"], v["L%g" % l]["med_signed"])
                     for l in VAL_LENGTHS if l > 0)), flush=True)

    bins = torch.as_tensor(PT.BINS)
    t_ckpt = time.time()
    t0 = time.time()
    n = len(x_all)
    net.train()
    while step < args.steps and not stop["now"]:
        g = np.random.default_rng([args.seed, 7, step])  # the batch is a pure function of (seed, step)
        idx = g.integers(0, n, args.batch)
        xb = x_all[idx].astype(np.float32)
        fa = g.random(args.batch) < 0.5  # flips along and across: exact symmetries of a blur
        xb[fa] = xb[fa][:, :, ::-1]
        fc = g.random(args.batch) < 0.5
        xb[fc] = xb[fc][:, ::-1, :]
        Lb = L_all[idx]
        target = torch.from_numpy(PT.two_hot(Lb))
        for grp in opt.param_groups:
            grp["lr"] = lr_at(args, step)
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=args.bf16):
            logits = net(torch.from_numpy(np.ascontiguousarray(xb))[:, None])
        logp = F.log_softmax(logits.float(), 1)
        ce = -(target * logp).sum(1).mean()
        e = (logp.exp() * bins).sum(1)
        l1 = (e - torch.from_numpy(np.minimum(Lb, PT.L_MAX))).abs().mean()
        loss = ce + args.l1_weight * l1
        opt.zero_grad()
        loss.backward()
        opt.step()
        step += 1
        if step % 50 == 0:
            print("step %d loss %.4f ce %.4f l1 %.3f lr %.2e %.3f s/step" % (
                step, loss.item(), ce.item(), l1.item(), lr_at(args, step), (time.time() - t0) / 50), flush=True)
            t0 = time.time()
        if step % args.val_every == 0 or step == args.steps:
            validate()
        if time.time() - t_ckpt > args.ckpt_every:
            save()
            t_ckpt = time.time()
    save()
    if step >= args.steps:
        print("train: done at step %d" % step, flush=True)


if __name__ == "__main__":
    main()
