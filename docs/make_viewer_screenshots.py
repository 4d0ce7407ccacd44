"""Regenerate the README's ParaView and OVITO pictures (docs/img/paraview.png, docs/img/ovito.png).

Runs the demo scene (``taichidem demo --smoke``) unless a run file is given, then

* ParaView: ``pvpython`` opens ``run.h5.xdmf`` with ``OpenDataFile`` (the default reader, as File > Open
  does), splits particles from walls with *Extract Cells By Type*, draws the particles as spheres of
  their radius (Point Gaussian, Sphere preset, scale array ``radius``) coloured by speed and the walls
  as surfaces, and saves the view at a frame in the middle of the blade stroke (Debian's ParaView needs
  an X server to render: ``xvfb-run`` when ``DISPLAY`` is unset);
* OVITO: the ``ovito`` module imports the exported ``particles.pvd`` and renders the same frame with
  its software ray tracer (TachyonRenderer).

Needs Debian's ``paraview`` + ``python3-paraview`` (+ ``xvfb``) and ``pip install ovito``.

Usage: ``python docs/make_viewer_screenshots.py [--run RUN.h5] [--out docs/img]``.
"""
import argparse
import os
import shutil
import subprocess
import sys
import tempfile

HERE = os.path.dirname(os.path.abspath(__file__))
SIZE = (800, 450)

_PARAVIEW = r"""
import sys
from paraview.simple import *
fn, out, k, w, h = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4]), int(sys.argv[5])
r = OpenDataFile(fn)
r.UpdatePipelineInformation()
t = r.TimestepValues[k]
v = GetActiveViewOrCreate("RenderView")
v.ViewSize = [w, h]
v.ViewTime = t
v.OrientationAxesVisibility = 0
v.UseColorPaletteForBackground = 0
v.Background = [1, 1, 1]
parts = ExtractCellsByType(Input=r, CellTypes=["Vertex", "Polyvertex"])
walls = ExtractCellsByType(Input=r, CellTypes=["Triangle"])
dw = Show(walls, v)
dw.ColorArrayName = ["POINTS", ""]
dw.DiffuseColor = [0.6, 0.6, 0.65]
dw.Opacity = 0.35
dp = Show(parts, v)
dp.SetRepresentationType("Point Gaussian")
dp.ShaderPreset = "Sphere"
dp.ScaleByArray = 1
dp.SetScaleArray = ["POINTS", "radius"]
dp.UseScaleFunction = 0
dp.GaussianRadius = 1.0
ColorBy(dp, ("POINTS", "velocity", "Magnitude"))
dp.RescaleTransferFunctionToDataRange(True, False)
bar = GetScalarBar(GetColorTransferFunction("velocity"), v)
bar.Title = "speed [m/s]"
bar.ComponentTitle = ""
bar.TitleColor = bar.LabelColor = [0, 0, 0]
dp.SetScalarBarVisibility(v, True)
parts.UpdatePipeline(t)
b = parts.GetDataInformation().GetBounds()       # frame the particles (the walls reach far beyond)
c = [(b[0] + b[1]) / 2, (b[2] + b[3]) / 2, (b[4] + b[5]) / 2]
v.CameraFocalPoint = c
v.CameraPosition = [c[0] - 0.4, c[1] - 1.0, c[2] + 0.35]
v.CameraViewUp = [0, 0, 1]
v.ResetCamera(b)
GetActiveCamera().Dolly(1.4)
SaveScreenshot(out, v, ImageResolution=[w, h])
"""

_OVITO = r"""
import sys
from ovito.io import import_file
from ovito.vis import Viewport, TachyonRenderer
fn, out, k, w, h = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4]), int(sys.argv[5])
p = import_file(fn)
p.add_to_scene()
from ovito.modifiers import ColorCodingModifier
p.modifiers.append(ColorCodingModifier(property="Velocity Magnitude"))
vp = Viewport(type=Viewport.Type.Perspective, camera_dir=(0.45, 1.0, -0.45))
vp.zoom_all((w, h))
vp.render_image(size=(w, h), filename=out, frame=k, background=(1, 1, 1), renderer=TachyonRenderer())
"""


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--run", help="run file (default: run the smoke demo into a temporary directory)")
    ap.add_argument("--out", default=os.path.join(HERE, "img"))
    a = ap.parse_args()
    tmp = tempfile.mkdtemp(prefix="viewer-shots-")
    try:
        run = a.run
        if run is None:
            subprocess.run([sys.executable, "-m", "taichidem.app.cli", "demo", "--smoke", "--out", tmp], check=True)
            run = os.path.join(tmp, "run.h5")
        from taichidem.io import export_vtp, open_run, write_xdmf
        write_xdmf(run)
        with open_run(run) as r:
            k = r.n_frames // 2            # the middle of the run: the blade in the heap
        export_vtp(run, os.path.join(tmp, "vtp"), walls=False)
        os.makedirs(a.out, exist_ok=True)
        w, h = map(str, SIZE)
        pv = os.path.join(tmp, "pv.py")
        with open(pv, "w") as fh:
            fh.write(_PARAVIEW)
        cmd = [shutil.which("pvpython"), pv, run + ".xdmf", os.path.join(a.out, "paraview.png"), str(k), w, h]
        if not os.environ.get("DISPLAY"):
            cmd = ["xvfb-run", "-a", "-s", "-screen 0 1280x1024x24"] + cmd
        subprocess.run(cmd, check=True)
        ov = os.path.join(tmp, "ov.py")
        with open(ov, "w") as fh:
            fh.write(_OVITO)
        subprocess.run([sys.executable, ov, os.path.join(tmp, "vtp", "particles.pvd"),
                        os.path.join(a.out, "ovito.png"), str(k), w, h], check=True)
        for name in ("paraview.png", "ovito.png"):     # 256-colour palette: a third of the size
            from PIL import Image
            path = os.path.join(a.out, name)
            Image.open(path).convert("RGB").quantize(256).save(path, optimize=True)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
