#!/usr/bin/env python3
"""Gets the RAFT checkpoints and converts them into <repo>/weights/*.h5.

fetch_weights.py [--dest DIR] [--shared DIR] [--download-dir DIR] [--offline] [--only NAME,...]

Order:
  1. raft-small.h5 from the local copy SHARED/weights/raft-small.pth when it is
     there (sha256 checked against SHARED/weights/SHA256SUMS);
  2. whatever is still missing from the network: the authors' release archive
     models.zip (URL of princeton-vl/RAFT download_models.sh) and torchvision's
     raft_large / raft_small checkpoints (URLs of torchvision's weight enums).
Idempotent: a target whose file already holds a conversion of the same source
(source_sha256 attribute, same converter_version) is left alone.

Verification: raft-small.pth has a full sha256 (SHA256SUMS, also recorded
below). torchvision's file names carry the first 8 hex digits of their sha256,
which is what torchvision itself checks; we check the same prefix. The other
members of models.zip have no published hash: they are checked to be RAFT
checkpoints of the right variant (the converter's manifest check) and their
sha256 is printed and stored in the converted file, nothing more.

Exit status: 0 when every requested target is present afterwards, 3 when some
could not be obtained (each is listed on one line with the reason), 2 on usage
errors. Without internet it says so plainly once.
"""
import argparse
import os
import socket
import sys
import urllib.error
import urllib.request
import zipfile

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(HERE)
sys.path.insert(0, HERE)
import convert  # noqa: E402

# The environment overrides exist for testing the download path against a local server.
MODELS_ZIP_URL = os.environ.get("SHUTTERSCOPE_MODELS_ZIP_URL",
                                "https://dl.dropboxusercontent.com/s/4j4z58wuv8o0mfz/models.zip")
TV = os.environ.get("SHUTTERSCOPE_TORCHVISION_MODELS_URL", "https://download.pytorch.org/models/")
RAFT_SMALL_SHA256 = "c7d41b9cc88442bb8aa911dbb33086dac55a226394b142937ff22d5578717332"

# target file -> where it comes from. "sha256": full hash when published,
# "sha256_prefix": torchvision's file-name prefix, neither: unverifiable.
TARGETS = [
    dict(out="raft-small.h5", variant="small", archive=MODELS_ZIP_URL, member="models/raft-small.pth",
         sha256=RAFT_SMALL_SHA256, shared="weights/raft-small.pth",
         what="authors' RAFT-small, FlyingChairs + FlyingThings"),
    dict(out="raft-large.h5", variant="large", archive=MODELS_ZIP_URL, member="models/raft-things.pth",
         what="authors' RAFT (large), FlyingChairs + FlyingThings"),
    dict(out="raft-sintel.h5", variant="large", archive=MODELS_ZIP_URL, member="models/raft-sintel.pth",
         what="authors' RAFT (large), C+T+S+K+H fine-tuned (Sintel submission)"),
    dict(out="raft-kitti.h5", variant="large", archive=MODELS_ZIP_URL, member="models/raft-kitti.pth",
         what="authors' RAFT (large), raft-sintel fine-tuned on KITTI"),
    dict(out="raft-chairs.h5", variant="large", archive=MODELS_ZIP_URL, member="models/raft-chairs.pth",
         what="authors' RAFT (large), FlyingChairs only"),
    dict(out="raft-small-tv-C_T_V2.h5", variant="small", url=TV + "raft_small_C_T_V2-01064c6d.pth",
         sha256_prefix="01064c6d", what="torchvision Raft_Small_Weights.C_T_V2"),
    dict(out="raft-large-tv-C_T_V2.h5", variant="large", url=TV + "raft_large_C_T_V2-1bb1363a.pth",
         sha256_prefix="1bb1363a", what="torchvision Raft_Large_Weights.C_T_V2"),
    dict(out="raft-large-tv-C_T_SKHT_V2.h5", variant="large", url=TV + "raft_large_C_T_SKHT_V2-ff5fadd5.pth",
         sha256_prefix="ff5fadd5", what="torchvision Raft_Large_Weights.C_T_SKHT_V2"),
]


class FetchError(Exception):
    """One-line reason a target could not be obtained."""


class Offline(FetchError):
    pass


def sha256_of(path):
    return convert.sha256_of(path)


def up_to_date(out_path, source_sha=None, source_url=None):
    """True when out_path already holds a conversion of this source by this converter."""
    if not os.path.exists(out_path):
        return False
    try:
        import h5py
        with h5py.File(out_path, "r") as f:
            a = f.attrs
            if a.get("format") != "shutterscope-weights" or a.get("converter_version") != convert.CONVERTER_VERSION:
                return False
            if source_sha is not None:
                return a.get("source_sha256") == source_sha
            return source_url is not None and a.get("source_url") == source_url
    except (OSError, KeyError):
        return False


def verify(path, t):
    digest = sha256_of(path)
    if t.get("sha256") and digest != t["sha256"]:
        raise FetchError("%s: sha256 %s does not match the published %s" % (os.path.basename(path), digest,
                                                                           t["sha256"]))
    if t.get("sha256_prefix") and not digest.startswith(t["sha256_prefix"]):
        raise FetchError("%s: sha256 %s does not start with %s (the prefix in its file name)"
                         % (os.path.basename(path), digest, t["sha256_prefix"]))
    return digest


def download(url, dest):
    """url -> dest via dest.part; raises Offline when the host cannot be reached."""
    if os.path.exists(dest):
        return dest
    os.makedirs(os.path.dirname(dest), exist_ok=True)
    part = dest + ".part"
    try:
        req = urllib.request.Request(url, headers={"User-Agent": "shutterscope-fetch-weights"})
        with urllib.request.urlopen(req, timeout=30) as r, open(part, "wb") as f:
            while True:
                block = r.read(1 << 20)
                if not block:
                    break
                f.write(block)
        os.replace(part, dest)
        return dest
    except (urllib.error.URLError, socket.timeout, socket.gaierror, ConnectionError) as e:
        reason = getattr(e, "reason", e)
        if isinstance(e, urllib.error.HTTPError):
            raise FetchError("%s: HTTP %d" % (url, e.code))
        raise Offline("no internet: cannot reach %s (%s)" % (url.split("/")[2], reason))
    finally:
        if os.path.exists(part):
            os.unlink(part)


def convert_into(src, t, dest_dir, extra):
    out = os.path.join(dest_dir, t["out"])
    try:
        variant, naming, fmt, tensors = convert.convert_raft(src, out, compress=False, extra_attrs=extra)
    except convert.ConvertError as e:
        raise FetchError("%s: %s" % (t["out"], e))
    if variant != t["variant"]:
        os.unlink(out)
        raise FetchError("%s: source is RAFT-%s, expected RAFT-%s" % (t["out"], variant, t["variant"]))
    return "%s <- %s (%s, %d tensors, %d parameters)" % (t["out"], os.path.basename(src), t["what"], len(tensors),
                                                         convert.unique_param_count(tensors))


def from_shared(t, shared, dest_dir):
    src = os.path.join(shared, t["shared"])
    if not os.path.exists(src):
        return None
    sums = os.path.join(os.path.dirname(src), "SHA256SUMS")
    expected = t["sha256"]
    if os.path.exists(sums):
        for line in open(sums):
            parts = line.split()
            if len(parts) == 2 and parts[1].lstrip("*") == os.path.basename(src):
                expected = parts[0]
    if expected != t["sha256"]:
        raise FetchError("%s lists %s for %s, this tool knows %s" % (sums, expected, os.path.basename(src),
                                                                    t["sha256"]))
    out = os.path.join(dest_dir, t["out"])
    if up_to_date(out, source_sha=expected):
        return "%s is up to date (from %s)" % (t["out"], src)
    verify(src, t)
    return convert_into(src, t, dest_dir, {"source_url": "file://" + os.path.abspath(src)})


def from_network(t, dest_dir, dl_dir, offline):
    url = t.get("url") or t["archive"]
    out = os.path.join(dest_dir, t["out"])
    if up_to_date(out, source_sha=t.get("sha256"), source_url=url if not t.get("sha256") else None):
        return "%s is up to date" % t["out"]
    if offline:
        raise Offline("offline: not downloading %s" % url)
    if "url" in t:
        src = download(url, os.path.join(dl_dir, url.rsplit("/", 1)[1]))
        try:
            verify(src, t)
        except FetchError:
            os.unlink(src)  # never reuse a bad download
            raise
        return convert_into(src, t, dest_dir, {"source_url": url})
    archive = download(url, os.path.join(dl_dir, "models.zip"))
    try:
        with zipfile.ZipFile(archive) as z:
            # Expected at models/<file>; accept the file under any folder of the archive.
            base = os.path.basename(t["member"])
            found = [n for n in z.namelist() if n == t["member"]] or \
                    [n for n in z.namelist() if os.path.basename(n) == base]
            if not found:
                raise FetchError("%s has no %s" % (archive, t["member"]))
            z.extract(found[0], dl_dir)
            member = os.path.join(dl_dir, found[0])
    except zipfile.BadZipFile:
        os.unlink(archive)  # a captive portal or an HTML error page: try again next time
        raise FetchError("%s is not a zip archive (download replaced by an error page?)" % url)
    try:
        digest = verify(member, t)
    except FetchError:
        os.unlink(member)
        os.unlink(archive)
        raise
    msg = convert_into(member, t, dest_dir, {"source_url": url, "source_member": t["member"]})
    return msg + ("" if t.get("sha256") else " [no published sha256; got %s]" % digest)


def main(argv=None):
    ap = argparse.ArgumentParser(description="download + convert the RAFT weights")
    ap.add_argument("--dest", default=os.path.join(REPO, "weights"))
    ap.add_argument("--shared", default=os.path.join(os.path.dirname(REPO), "shared"),
                    help="read-only data folder holding weights/raft-small.pth (default ../shared)")
    ap.add_argument("--download-dir", default=os.path.join(
        os.environ.get("XDG_CACHE_HOME", os.path.expanduser("~/.cache")), "shutterscope", "downloads"))
    ap.add_argument("--offline", action="store_true", help="use only the local copy, never the network")
    ap.add_argument("--only", help="comma-separated target files, e.g. raft-small.h5,raft-large.h5")
    args = ap.parse_args(argv)
    targets = TARGETS
    if args.only:
        wanted = [w.strip() for w in args.only.split(",") if w.strip()]
        unknown = [w for w in wanted if w not in {t["out"] for t in TARGETS}]
        if unknown:
            print("fetch_weights: error: unknown target %s (known: %s)" % (
                ", ".join(unknown), ", ".join(t["out"] for t in TARGETS)), file=sys.stderr)
            return 2
        targets = [t for t in TARGETS if t["out"] in wanted]
    os.makedirs(args.dest, exist_ok=True)
    missing, offline_said = [], False
    offline = args.offline
    for t in targets:
        try:
            msg = None
            if t.get("shared"):
                try:
                    msg = from_shared(t, args.shared, args.dest)
                except FetchError as e:  # a damaged local copy: say so, then try the network
                    print("fetch_weights: local copy refused: %s" % e, file=sys.stderr)
            if msg is None:
                msg = from_network(t, args.dest, args.download_dir, offline)
            print("fetch_weights: " + msg)
        except Offline as e:
            if not offline_said:
                print("fetch_weights: " + str(e), file=sys.stderr)
                offline_said = True
            offline = True  # one unreachable host is enough: do not wait out every timeout
            missing.append(t["out"])
        except FetchError as e:
            print("fetch_weights: could not get %s: %s" % (t["out"], e), file=sys.stderr)
            missing.append(t["out"])
    if missing:
        print("fetch_weights: not obtained: %s" % ", ".join(missing), file=sys.stderr)
        return 3
    return 0


if __name__ == "__main__":
    sys.exit(main())
