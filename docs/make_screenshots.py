"""Regenerate the viewer screenshots of the README (docs/img/live_demo.png, docs/img/replay.png).

Runs the demo scene (``--smoke`` size by default) with a live viewer attached, photographs the live page
with headless Chromium in the middle of the blade stroke, writes the run to HDF5, then serves the run
file for replay and photographs a frame of it. Needs Debian's ``chromium``.

Chromium without a GPU renders WebGL in software (SwiftShader) and viser then shows a "Software WebGL
rendering detected" notice in the top-left corner; the pictures are cropped to leave it out.

Usage: ``python docs/make_screenshots.py [--full] [--out docs/img]`` (smoke: about 3 min on 2 cores).
"""
import argparse
import os
import shutil
import subprocess
import sys
import tempfile

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
CROP_LEFT = 330          # px: the software-WebGL notice occupies x < 320 at the top left


def screenshot(url, out, size=(1280, 800), budget_ms=12000):
    d = tempfile.mkdtemp(prefix="chromium-")
    raw = out + ".raw.png"
    try:
        subprocess.run([CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--no-first-run",
                        "--disable-background-networking", "--disable-component-update", "--disable-sync",
                        f"--user-data-dir={d}", f"--window-size={size[0]},{size[1]}",
                        f"--virtual-time-budget={budget_ms}", f"--screenshot={raw}", url],
                       capture_output=True, timeout=180, check=False)
    finally:
        shutil.rmtree(d, ignore_errors=True)
    from PIL import Image
    img = Image.open(raw).convert("RGB")
    img.crop((CROP_LEFT, 0, img.width, img.height)).save(out, optimize=True)
    os.remove(raw)
    a = np.asarray(Image.open(out), np.float64)
    print(f"{out}: {a.shape[1]}x{a.shape[0]}, pixel variance {a.var():.0f}")
    return a


def replay_shot(serve_replay, run_path, out):
    rs = serve_replay(run_path, port=0, block=False, verbose=False)
    try:
        rs.frame_slider.value = int(0.8 * (rs.run.n_frames - 1))
        screenshot(rs.url, os.path.join(out, "replay.png"))
    finally:
        rs.stop()


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--full", action="store_true", help="the full-size demo scene (default: smoke size)")
    ap.add_argument("--out", default=os.path.join(HERE, "img"))
    ap.add_argument("--replay-only", metavar="RUN_H5", help="only photograph the replay of this run file")
    args = ap.parse_args(argv)
    if CHROMIUM is None:
        sys.exit("chromium not found (apt-get install -y chromium)")
    sys.path.insert(0, os.path.dirname(HERE))
    import taichidem as td
    from taichidem.app.viewer import ViewerOperation, serve_replay
    from taichidem.io import WriterHDF5
    from taichidem.models import RollingEPSD, hertz_mindlin
    from taichidem.spreading import demo_study
    td.init(arch="cpu")
    os.makedirs(args.out, exist_ok=True)
    if args.replay_only:
        replay_shot(serve_replay, args.replay_only, args.out)
        return
    work = tempfile.mkdtemp(prefix="taichidem-shots-")
    st = demo_study(smoke=not args.full)
    sim = st.build(hertz_mindlin(rolling=RollingEPSD()))
    run_path = os.path.join(work, "run.h5")
    writer = sim.add_operation(WriterHDF5(run_path, trigger=td.Every(time=0.5e-3)))
    view = sim.add_operation(ViewerOperation(port=0, every=td.Every(time=0.5e-3), max_fps=None, verbose=False,
                                             follow="blade"))
    st.settle(max_time=0.02)
    st.open_gate()
    dist = st.plate_length - st.recoater_start + 4 * st.gap + 1e-4
    st.motion.add_stroke(start=sim.time, duration=dist / st.speed, velocity=[st.speed, 0, 0])
    t0, t1 = sim.time, st.motion.end_time()
    sim.run(until=t0 + 0.55 * (t1 - t0))                 # blade in the middle of the plate
    import time
    time.sleep(2.0)                                      # let the server thread draw the last frame
    screenshot(view.url, os.path.join(args.out, "live_demo.png"))
    sim.run(until=t1)
    sim.close()
    view.close()
    replay_shot(serve_replay, run_path, args.out)
    shutil.rmtree(work, ignore_errors=True)
    _ = writer


if __name__ == "__main__":
    main()
