#!/usr/bin/env python3
"""check_fetch.py [SHARED_DIR] — exercises fetch_weights.py's network path without internet.

Serves a temporary folder over HTTP on 127.0.0.1 and points fetch_weights at it:
  * models.zip holding models/raft-things.pth (a legacy, authors-named,
    "module."-prefixed RAFT-large checkpoint made from the committed fixture
    weights) and, when SHARED_DIR has it, the official raft-small.pth: both are
    downloaded, extracted, verified and converted; a second run leaves them alone;
  * a torchvision file whose sha256 does not start with the prefix in its name:
    refused, and the bad download is deleted so it is fetched again next time;
  * an archive URL that serves an HTML page: refused as "not a zip archive";
  * a URL on a closed port: "no internet" said once, every target listed as
    not obtained, exit status 3.
Exit 0 with one summary line, 1 with the first failure.
"""
import contextlib
import functools
import http.server
import io
import os
import shutil
import sys
import tempfile
import threading
import zipfile

import h5py
import numpy as np
import torch

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
import convert  # noqa: E402
import fetch_weights  # noqa: E402


def fail(msg):
    print("check_fetch: FAIL: " + msg, file=sys.stderr)
    sys.exit(1)


def run(args):
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = fetch_weights.main(args)
    return rc, out.getvalue(), err.getvalue()


def large_checkpoint(path):
    fixtures = os.path.join(os.path.dirname(HERE), "tests", "data")
    with h5py.File(os.path.join(fixtures, "raft_large_random_weights.h5"), "r") as f:
        sd = {"module." + n: torch.from_numpy(np.ascontiguousarray(f[n][()]))
              for n in convert.authors_raft_manifest("large")}
    torch.save(sd, path, _use_new_zipfile_serialization=False)


def main():
    torch.set_num_threads(2)
    shared = sys.argv[1] if len(sys.argv) > 1 else ""
    official = os.path.join(shared, "weights", "raft-small.pth") if shared else ""
    have_small = bool(official) and os.path.exists(official)
    root = tempfile.mkdtemp(prefix="ss_check_fetch_")
    try:
        srv = os.path.join(root, "srv")
        os.makedirs(os.path.join(srv, "tv"))
        things = os.path.join(root, "raft-things.pth")
        large_checkpoint(things)
        with zipfile.ZipFile(os.path.join(srv, "models.zip"), "w") as z:
            z.write(things, "models/raft-things.pth")
            if have_small:
                z.write(official, "models/raft-small.pth")
        shutil.copy(things, os.path.join(srv, "tv", "raft_large_C_T_V2-1bb1363a.pth"))  # wrong sha prefix
        with open(os.path.join(srv, "error.zip"), "w") as f:
            f.write("<html>quota exceeded</html>\n")

        handler = functools.partial(type("Quiet", (http.server.SimpleHTTPRequestHandler,),
                                         {"log_message": lambda *a: None}), directory=srv)
        httpd = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
        threading.Thread(target=httpd.serve_forever, daemon=True).start()
        base = "http://127.0.0.1:%d/" % httpd.server_address[1]

        def target(name):
            return next(t for t in fetch_weights.TARGETS if t["out"] == name)

        for t in fetch_weights.TARGETS:
            if "archive" in t:
                t["archive"] = base + "models.zip"
            else:
                t["url"] = base + "tv/" + t["url"].rsplit("/", 1)[1]
        dest, dl = os.path.join(root, "weights"), os.path.join(root, "downloads")
        common = ["--dest", dest, "--shared", os.path.join(root, "no-shared"), "--download-dir", dl]
        wanted = "raft-large.h5" + (",raft-small.h5" if have_small else "")

        rc, out, err = run(common + ["--only", wanted])
        if rc != 0:
            fail("download + convert returned %d: %s" % (rc, err.strip()))
        with h5py.File(os.path.join(dest, "raft-large.h5"), "r") as f:
            if f.attrs["variant"] != "large" or f.attrs["source_url"] != base + "models.zip" \
                    or f.attrs["source_sha256"] != convert.sha256_of(things) or len(f.keys()) != 162:
                fail("raft-large.h5 has the wrong content or attributes")
        if have_small:
            with h5py.File(os.path.join(dest, "raft-small.h5"), "r") as f:
                if f.attrs["source_sha256"] != fetch_weights.RAFT_SMALL_SHA256:
                    fail("raft-small.h5 does not record the official sha256")
        rc, out, err = run(common + ["--only", wanted])
        if rc != 0 or out.count("is up to date") != len(wanted.split(",")):
            fail("second run was not a no-op: %r %r" % (out, err))

        rc, out, err = run(common + ["--only", "raft-large-tv-C_T_V2.h5"])
        if rc != 3 or "does not start with 1bb1363a" not in err:
            fail("a file with the wrong sha256 prefix was not refused: %r" % err)
        if os.path.exists(os.path.join(dl, "raft_large_C_T_V2-1bb1363a.pth")) or \
                os.path.exists(os.path.join(dest, "raft-large-tv-C_T_V2.h5")):
            fail("the refused download (or a conversion of it) was kept")

        target("raft-chairs.h5")["archive"] = base + "error.zip"
        rc, out, err = run(common + ["--only", "raft-chairs.h5", "--download-dir", os.path.join(root, "dl2")])
        if rc != 3 or "not a zip archive" not in err:
            fail("an HTML page served as models.zip was not refused: %r" % err)

        for t in fetch_weights.TARGETS:
            t["archive" if "archive" in t else "url"] = "http://127.0.0.1:1/" + t["out"]
        rc, out, err = run(["--dest", os.path.join(root, "w3"), "--shared", os.path.join(root, "no-shared"),
                            "--download-dir", os.path.join(root, "dl3")])
        if rc != 3 or err.count("no internet") != 1 or "not obtained: raft-small.h5" not in err:
            fail("unreachable host not reported once with every target listed: %r" % err)
        httpd.shutdown()
    finally:
        shutil.rmtree(root, ignore_errors=True)
    print("check_fetch: ok: download, zip extraction, conversion, idempotence, prefix refusal, HTML refusal, "
          "offline report%s" % ("" if have_small else " (official raft-small not available: skipped its hash)"))


if __name__ == "__main__":
    main()
