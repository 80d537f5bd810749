"""Trains the blur classifier on synthetic blur rendered on the fly (synth.py).

Resumable: every --ckpt-every seconds (and on SIGTERM/SIGINT) it writes
<out>/ckpt.pt atomically with the model, optimizer, step and the torch RNG
state; starting it again with the same command continues from there. The
data of step s is a pure function of (--seed, s). (Rendering it ahead in a
second process was measured: 0.25-0.29 s/step either way on the 2-core
machine, where torch already keeps both cores busy, so it was dropped.)
Validation (a fixed, seeded set rendered from the held-out bsds500-test
photos, plus a false-blur probe of motionless upscaled patches) runs every
--val-every steps; results are appended to <out>/log.jsonl, the best model
so far (lowest validation end-point error, subpixel decoder) is kept in
<out>/best.pt and the latest validated one in <out>/last-validated.pt, both
for convert_ckpt.py.

Usage (CPU, niced, in the background):
  nohup nice -n 10 /usr/bin/python3 weights-tools/blurnet/train.py --out build-blur/train \
      > build-blur/train/stdout.txt 2>&1 &
Uses CUDA when available.
"""
import argparse
import json
import os
import signal
import sys
import time

import numpy as np
import torch

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import evaluate  # noqa: E402
import labels  # noqa: E402
import model as M  # noqa: E402
import synth  # noqa: E402


def atomic_save(obj, path):
    tmp = path + ".tmp"
    torch.save(obj, tmp)
    os.replace(tmp, path)


def batch_for_step(seed, step, imgs, B, P, soft_prob, n_phases):
    """The training batch of one step, a pure function of (seed, step): a
    resumed run renders exactly the data it would have seen, and no
    generator state has to be checkpointed. Returns rgb uint8 (B,P,P,3),
    K float32 (B,2,P,P) and the supervised output phases."""
    rng = np.random.default_rng([seed, step])
    xs, ks = [], []
    for _ in range(B):
        rgb, K = synth.render(rng, imgs, P, soft_prob=soft_prob)
        xs.append(rgb)
        ks.append(K)
    # A random subset of the 16 stride-4 output phases each step: the loss
    # sees 1/4 of the pixels (neighbours carry nearly the same label) at 1/4
    # of the cost of the last, full-resolution layer.
    sel = rng.choice(16, size=min(16, n_phases), replace=False)
    return np.stack(xs), np.stack(ks), [(int(p) // 4, int(p) % 4) for p in sel]


def make_val(imgs, n, P, seed=12345):
    rng = np.random.default_rng(seed)
    xs, ks = [], []
    for _ in range(n):
        rgb, K = synth.render(rng, imgs, P)
        xs.append(rgb)
        ks.append(K)
    return np.stack(xs), np.stack(ks)


def make_false_blur_probe(imgs, n, P, seed=777):
    """Motionless held-out patches upscaled like the 640x480 BSDS clips of
    the BSD-like benchmark (481x321 photos)."""
    return synth.render_stills_upscaled(imgs, n, P, synth.BSD_LIKE_UPSCALE, seed)


@torch.no_grad()
def validate(net, val, u_cls, v_cls, device, probe, bs=8):
    net.eval()
    xs, ks = val
    res = {"epe_subpixel": [], "epe_argmax": [], "ang": [], "mag_abs": []}
    loss = 0.0
    for i in range(0, len(xs), bs):
        x = M.rgb_to_input(xs[i:i + bs]).to(device)
        K = torch.from_numpy(ks[i:i + bs]).to(device)
        lg = net(x)
        tu, tv = labels.soft_targets(K, u_cls, v_cls)
        loss += float(labels.soft_ce(lg[:, :len(u_cls)], tu) + labels.soft_ce(lg[:, len(u_cls):], tv)) * len(x)
        for mode in ["subpixel", "argmax"]:
            Kh, _ = labels.decode(lg, u_cls, v_cls, mode)
            epe, mag, ang = labels.errors(Kh, K)
            res["epe_" + mode].append(epe.flatten().cpu())
            if mode == "subpixel":
                big = K.norm(dim=1) >= 4
                res["ang"].append(ang[big].cpu())
                res["mag_abs"].append(mag.abs().flatten().cpu())
    false_blur = (evaluate.still_blur_lengths(net, probe, u_cls, v_cls, device, bs) > 1).float().mean()
    net.train()
    out = {"val_loss": loss / len(xs), "false_blur_upscaled_still": float(false_blur)}
    for k, v in res.items():
        v = torch.cat(v)
        out[k + "_mean"] = float(v.mean())
        out[k + "_median"] = float(v.median())
    return out


def learning_rate(args, step):
    """Warm-up, then halve the rate every 40k steps; with --cosine-from, a
    cosine decay from the rate reached at that step down to lr-min-ratio of
    it, held after cosine-steps. The schedule is a pure function of the step,
    so a resumed run continues it exactly."""
    def halving(s):
        return args.lr * min(1.0, (s + 1) / 300.0) * (0.5 ** (s // 40000))
    # A run started from shipped weights has a fresh Adam state: its first
    # updates are sign-like at the full rate, so they ramp up again.
    rewarm = 1.0 if args.init_step is None else min(1.0, (step - args.init_step + 1) / 300.0)
    if args.cosine_from is None or step < args.cosine_from:
        return halving(step) * rewarm
    base = halving(args.cosine_from)
    t = min(1.0, (step - args.cosine_from) / float(args.cosine_steps))
    return rewarm * base * (args.lr_min_ratio + (1 - args.lr_min_ratio) * 0.5 * (1 + np.cos(np.pi * t)))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default="build-blur/train")
    ap.add_argument("--widths", default="32,64,128,128,256")
    ap.add_argument("--u-max", type=int, default=labels.U_MAX)
    ap.add_argument("--v-max", type=int, default=labels.V_MAX)
    ap.add_argument("--patch", type=int, default=128)
    ap.add_argument("--batch", type=int, default=6)
    ap.add_argument("--lr", type=float, default=5e-4)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--max-steps", type=int, default=10 ** 9)
    ap.add_argument("--ckpt-every", type=float, default=240.0, help="seconds")
    ap.add_argument("--val-every", type=int, default=400)
    ap.add_argument("--val-size", type=int, default=48)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--cosine-from", type=int, default=None,
                    help="step at which the rate starts a cosine decay (replaces the 40k halving from then on)")
    ap.add_argument("--cosine-steps", type=int, default=20000, help="length of the cosine decay")
    ap.add_argument("--lr-min-ratio", type=float, default=0.05, help="rate at the end of the decay, as a fraction")
    ap.add_argument("--phases", type=int, default=4,
                    help="output phases (of 16) supervised per step; 16 = every pixel")
    ap.add_argument("--max-images", type=int, default=0,
                    help="use only the first N training and validation photos (0: all; for tests)")
    ap.add_argument("--soft-prob", type=float, default=0.0,
                    help="share of training sources made soft (upscaled 1.1-2.2x or lens-blurred); the "
                         "validation set stays sharp so its EPE compares across runs")
    ap.add_argument("--init-weights", default=None,
                    help="start a new run (no ckpt.pt in --out yet) from shipped HDF5 weights, e.g. "
                         "weights/blurnet.h5: the step count and the best validation EPE continue from the "
                         "file's attributes, the optimizer starts fresh with a 300-step warm-up. This is the "
                         "resume path when the checkpoint folder was lost with its machine.")
    args = ap.parse_args()
    args.init_step = None

    torch.set_num_threads(args.threads)
    device = torch.device("cuda" if torch.cuda.is_available() else "cpu")
    os.makedirs(args.out, exist_ok=True)
    ckpt_path = os.path.join(args.out, "ckpt.pt")
    best_path = os.path.join(args.out, "best.pt")
    last_path = os.path.join(args.out, "last-validated.pt")
    log_path = os.path.join(args.out, "log.jsonl")

    widths = tuple(int(w) for w in args.widths.split(","))
    u_cls, v_cls = labels.default_tables(args.u_max, args.v_max)
    config = {"widths": widths, "u_classes": u_cls.tolist(), "v_classes": v_cls.tolist(),
              "patch": args.patch, "batch": args.batch, "lr": args.lr, "soft_prob": args.soft_prob}
    torch.manual_seed(args.seed)  # before the net: its initial weights come from this generator
    net = M.BlurNet(widths, len(u_cls), len(v_cls)).to(device)
    opt = torch.optim.Adam(net.parameters(), lr=args.lr)
    step, best, samples, train_seconds = 0, float("inf"), 0, 0.0
    start_from_weights = False
    if os.path.exists(ckpt_path):
        ck = torch.load(ckpt_path, map_location=device)
        if tuple(ck["config"]["widths"]) != widths or ck["config"]["u_classes"] != config["u_classes"] \
                or ck["config"]["v_classes"] != config["v_classes"]:
            sys.exit("train.py: %s was trained with another configuration; use another --out" % ckpt_path)
        net.load_state_dict(ck["model"])
        opt.load_state_dict(ck["opt"])
        step, best, samples = ck["step"], ck["best"], ck["samples"]
        train_seconds = ck.get("train_seconds", 0.0)
        args.init_step = ck["config"].get("init_step")
        config.update({k: ck["config"][k] for k in ("init_step", "init_from") if k in ck["config"]})
        torch.set_rng_state(ck["torch_rng"])
        print("resumed from step", step, flush=True)
    elif args.init_weights:
        init_net, iu, iv, attrs = M.load_h5(args.init_weights)
        if init_net.widths != widths or iu.tolist() != config["u_classes"] or iv.tolist() != config["v_classes"]:
            sys.exit("train.py: %s has other widths or class tables than this run" % args.init_weights)
        net.load_state_dict(init_net.state_dict())
        step = int(attrs.get("train_step", 0))
        samples = step * args.batch
        if "val_metrics" in attrs:
            best = json.loads(attrs["val_metrics"])["epe_subpixel_mean"]
        args.init_step = step
        config["init_step"] = step
        config["init_from"] = {"path": args.init_weights, "source_sha256": attrs.get("source_sha256")}
        print("started from %s at step %d (best val EPE %.3f)" % (args.init_weights, step, best), flush=True)
        start_from_weights = True

    imgs = synth.load_images("train", limit=args.max_images)
    val_imgs = synth.load_images("val", limit=args.max_images)  # held out: validation and probe only
    val = make_val(val_imgs, args.val_size, args.patch)
    probe = make_false_blur_probe(val_imgs, max(2, args.val_size // 3), args.patch)
    print("train images %d, val patches %d, device %s" % (len(imgs), len(val[0]), device), flush=True)

    def validate_and_log(**extra):
        m = validate(net, val, u_cls, v_cls, device, probe)
        m.update({"step": step, "samples": samples, "time": time.time(), "train_seconds": train_seconds}, **extra)
        with open(log_path, "a") as f:
            f.write(json.dumps(m) + "\n")
        print("val", json.dumps(m), flush=True)
        return m

    if start_from_weights:
        # The starting point's own figures, on this run's validation and probe.
        validate_and_log(start=True)

    def checkpoint():
        atomic_save({"model": net.state_dict(), "opt": opt.state_dict(), "step": step, "best": best,
                     "samples": samples, "train_seconds": train_seconds, "config": config,
                     "torch_rng": torch.get_rng_state()}, ckpt_path)

    stop = {"flag": False}

    def on_signal(signum, frame):
        stop["flag"] = True

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)

    last_ckpt = time.time()
    run_loss, run_n, t_window = 0.0, 0, time.time()
    while step < args.max_steps and not stop["flag"]:
        t0 = time.time()
        lr = learning_rate(args, step)
        for g in opt.param_groups:
            g["lr"] = lr
        rgb, K, phases = batch_for_step(args.seed, step, imgs, args.batch, args.patch, args.soft_prob, args.phases)
        x = M.rgb_to_input(rgb).to(device)
        K = torch.from_numpy(K).to(device)
        outs = net.forward_phases(x, phases)
        loss = sum(labels.soft_ce_gather(o, K[:, :, py::4, px::4], u_cls, v_cls) for o, (py, px) in zip(outs, phases))
        loss = loss / len(phases)
        opt.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(net.parameters(), 5.0)
        opt.step()
        step += 1
        samples += args.batch
        train_seconds += time.time() - t0
        run_loss += float(loss)
        run_n += 1
        if step % 50 == 0:
            print("step %d loss %.4f lr %.2e %.2f s/step" % (step, run_loss / run_n, lr,
                                                             (time.time() - t_window) / run_n), flush=True)
            with open(log_path, "a") as f:
                f.write(json.dumps({"step": step, "train_loss": run_loss / run_n, "lr": lr,
                                    "s_per_step": (time.time() - t_window) / run_n, "samples": samples,
                                    "train_seconds": train_seconds, "time": time.time()}) + "\n")
            run_loss, run_n, t_window = 0.0, 0, time.time()
        if step % args.val_every == 0:
            m = validate_and_log()
            # The latest validated model, exportable like best.pt: a run whose
            # selection metric stalls (a fine-tune on another data mix) is
            # judged on other figures, and ckpt.pt is not readable without torch.
            validated = {"model": net.state_dict(), "config": config, "step": step, "val": m}
            atomic_save(validated, last_path)
            if m["epe_subpixel_mean"] < best:
                best = m["epe_subpixel_mean"]
                atomic_save(validated, best_path)
            checkpoint()
            last_ckpt = time.time()
        if time.time() - last_ckpt > args.ckpt_every:
            checkpoint()
            last_ckpt = time.time()
    checkpoint()
    print("stopped at step", step, flush=True)


if __name__ == "__main__":
    main()
