"""Label tables, soft targets and the two decoders of the blur classifier.

Gong et al. classify the horizontal (u) and vertical (v) blur components
independently; their label tables were never released, so ours are:
  u = 0, 1, ..., U_MAX px            (kx >= 0 by the modulo-pi convention)
  v = -V_MAX, ..., V_MAX px, 1 px steps
stored in the weight file as "classes.u" / "classes.v" (px), which is all the
C++ decoder reads. The original nets use 39 u and 73 v classes; those counts
load too (the tables come from the file).

Modulo-pi wrap: K and -K are the same blur. With kx near 0 the sign of ky is
arbitrary, so the v target splits between +ky and -ky with weight
a = 0.5 * clip(1 - kx / 1px, 0, 1) on the mirrored one (a = 1/2 at kx = 0:
both forms are equally right). The decoders therefore never average over
the whole v distribution: they take the expectation in a +-1 bin window
around the argmax, so a bimodal v picks one mode instead of their mean 0.
"""
import numpy as np
import torch

U_MAX = 26
V_MAX = 26


def default_tables(u_max=U_MAX, v_max=V_MAX):
    u = np.arange(0, u_max + 1, dtype=np.float32)
    v = np.arange(-v_max, v_max + 1, dtype=np.float32)
    return u, v


def two_hot(x, classes):
    """x (...) px -> (..., n) linear interpolation weights over a uniform table (clamped)."""
    c0, step, n = float(classes[0]), float(classes[1] - classes[0]), len(classes)
    f = ((x - c0) / step).clamp(0, n - 1)
    i0 = f.floor().long().clamp(max=n - 2)
    w1 = f - i0.float()
    out = torch.zeros(*x.shape, n, device=x.device)
    out.scatter_(-1, i0.unsqueeze(-1), (1 - w1).unsqueeze(-1))
    out.scatter_add_(-1, (i0 + 1).unsqueeze(-1), w1.unsqueeze(-1))
    return out


def soft_targets(K, u_cls, v_cls):
    """K (N,2,H,W) with kx >= 0 -> u target (N,H,W,nu), v target (N,H,W,nv)."""
    kx, ky = K[:, 0], K[:, 1]
    tu = two_hot(kx, u_cls)
    a = (0.5 * (1 - kx).clamp(0, 1)).unsqueeze(-1)
    tv = (1 - a) * two_hot(ky, v_cls) + a * two_hot(-ky, v_cls)
    return tu, tv


def _two_hot_index(x, classes):
    c0, step, n = float(classes[0]), float(classes[1] - classes[0]), len(classes)
    f = ((x - c0) / step).clamp(0, n - 1)
    i0 = f.floor().long().clamp(max=n - 2)
    return i0, f - i0.float()


def soft_ce_gather(logits, K, u_cls, v_cls):
    """The same loss as soft_ce(u) + soft_ce(v) with soft_targets(), computed by
    gathering the (at most four) log-probabilities the two-hot targets touch
    instead of building dense (N,H,W,n) targets. logits (N, nu+nv, h, w), K (N,2,h,w)."""
    nu = len(u_cls)
    kx, ky = K[:, 0], K[:, 1]
    lpu = torch.log_softmax(logits[:, :nu], 1)
    lpv = torch.log_softmax(logits[:, nu:], 1)

    def nll2(lp, x, cls):
        i0, w1 = _two_hot_index(x, cls)
        g0 = torch.gather(lp, 1, i0.unsqueeze(1))[:, 0]
        g1 = torch.gather(lp, 1, (i0 + 1).unsqueeze(1))[:, 0]
        return -((1 - w1) * g0 + w1 * g1)

    a = 0.5 * (1 - kx).clamp(0, 1)
    lu = nll2(lpu, kx, u_cls)
    lv = (1 - a) * nll2(lpv, ky, v_cls) + a * nll2(lpv, -ky, v_cls)
    return (lu + lv).mean()


def soft_ce(logits, target):
    """logits (N,n,H,W), target (N,H,W,n): mean over pixels of -sum t log p."""
    lp = torch.log_softmax(logits, 1).permute(0, 2, 3, 1)
    return -(target * lp).sum(-1).mean()


def decode(logits, u_cls, v_cls, mode="subpixel"):
    """logits (N, nu+nv, H, W) -> K (N,2,H,W) px, confidence (N,H,W).

    argmax: class value of the most probable class; confidence = its probability.
    subpixel: probability-weighted mean of the class values in the argmax bin
    and its two neighbours; confidence = the probability mass of that window.
    Confidence of K is the product of the u and v confidences."""
    nu = len(u_cls)
    out, conf = [], []
    for lg, cls in [(logits[:, :nu], u_cls), (logits[:, nu:], v_cls)]:
        p = torch.softmax(lg.double(), 1)
        c = torch.as_tensor(np.asarray(cls), dtype=torch.float64, device=lg.device).view(1, -1, 1, 1)
        am = p.argmax(1, keepdim=True)
        if mode == "argmax":
            out.append(torch.gather(c.expand_as(p), 1, am)[:, 0])
            conf.append(torch.gather(p, 1, am)[:, 0])
            continue
        idx = torch.arange(p.shape[1], device=lg.device).view(1, -1, 1, 1)
        win = ((idx - am).abs() <= 1).double()
        pw = p * win
        mass = pw.sum(1)
        out.append((pw * c).sum(1) / mass)
        conf.append(mass)
    K = torch.stack(out, 1).float()
    return K, (conf[0] * conf[1]).float()


def errors(K_hat, K):
    """Modulo-pi aware errors, per pixel: end-point, |K| error (signed), direction (deg)."""
    d1 = (K_hat - K).norm(dim=1)
    d2 = (K_hat + K).norm(dim=1)
    epe = torch.minimum(d1, d2)
    mag_err = K_hat.norm(dim=1) - K.norm(dim=1)
    a_hat = torch.atan2(K_hat[:, 1], K_hat[:, 0])
    a = torch.atan2(K[:, 1], K[:, 0])
    d = torch.remainder(a_hat - a, np.pi)
    ang = torch.minimum(d, np.pi - d) * 180 / np.pi
    return epe, mag_err, ang
