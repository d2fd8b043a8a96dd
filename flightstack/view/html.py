"""One self-contained HTML file for a scene: meshcat's viewer script inlined, the scene's
commands embedded (MessagePack, base64), a time read-out, nothing fetched from the network.

``#t=12.5`` in the URL pauses the animation at 12.5 s (handy for linking to a moment);
``&bare`` hides the read-out and the controls, ``&empty`` the vehicle (the browser tests'
screenshots).
"""

from __future__ import annotations

import base64
import html
import os
import tempfile
from importlib import resources
from pathlib import Path
from typing import Any

PAGE = """<!DOCTYPE html>
<html>
<head><meta charset="utf-8"><title>{title}</title>
<style>
body {{ margin: 0; }}
#meshcat-pane {{ width: 100vw; height: 100vh; overflow: hidden; }}
#readout {{ position: absolute; left: 10px; top: 8px; font: 14px monospace; color: #fff;
  background: rgba(0, 0, 0, 0.55); padding: 6px 9px; border-radius: 4px; white-space: pre; }}
</style></head>
<body>
<div id="meshcat-pane"></div>
<div id="readout">{title}</div>
<script>{viewer_js}</script>
<script>
var viewer = new MeshCat.Viewer(document.getElementById("meshcat-pane"));
var commands = {commands};
for (var i = 0; i < commands.length; i++) {{
  var raw = atob(commands[i]);
  var bytes = new Uint8Array(raw.length);
  for (var j = 0; j < raw.length; j++) bytes[j] = raw.charCodeAt(j);
  viewer.handle_command_bytearray(bytes);
}}
var readout = document.getElementById("readout");
var heading = {heading};
function showTime() {{
  var t = viewer.animator.actions.reduce(function (a, x) {{ return Math.max(a, x.time); }}, 0);
  readout.textContent = heading + "\\nt = " + t.toFixed(2) + " s of " +
    viewer.animator.duration.toFixed(2) + " s";
}}
if (/[#&]bare/.test(location.hash)) {{  // no read-out, no controls: for screenshots
  readout.style.display = "none";
  viewer.gui.domElement.style.display = "none";
}}
if (/[#&]empty/.test(location.hash)) {{  // the scene without the vehicle
  viewer.scene_tree.find(["meshcat", "hr01"]).set_property("visible", false);
}}
var m = /[#&]t=([0-9.]+)/.exec(location.hash);
if (m) {{
  viewer.animator.play();
  viewer.animator.pause();
  viewer.animator.seek(parseFloat(m[1]));
  viewer.set_dirty();
}}
setInterval(showTime, 100);
showTime();
window.replayReady = true;
</script>
</body>
</html>
"""


def viewer_script() -> str:
    """meshcat's bundled viewer (three.js, its controls and animation), from the installed
    package: the page needs nothing else."""
    return (
        resources.files("meshcat").joinpath("viewer/dist/main.min.js").read_text(encoding="utf-8")
    )


def scene_html(commands: list[dict[str, Any]], title: str) -> str:
    import umsgpack

    encoded = [base64.b64encode(umsgpack.packb(c)).decode("ascii") for c in commands]
    js_list = "[" + ",".join(f'"{e}"' for e in encoded) + "]"
    script = viewer_script().replace("</script", "<\\/script")
    return PAGE.format(
        title=html.escape(title),
        viewer_js=script,
        commands=js_list,
        heading=repr(title).replace("</", "<\\/"),
    )


def write_html(path: str | Path, commands: list[dict[str, Any]], title: str) -> Path:
    """Write the page atomically (a half-written file never replaces a good one)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    text = scene_html(commands, title)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # a page to share, not mkstemp's private 0600
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path
