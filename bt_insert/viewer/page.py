"""The viewer page: a self-contained HTML replay (or live view) of a run's tick log.

The page inlines py_trees_js and its JointJS stack (vendored under ``static/py_trees_js``,
see the README there), the viewer script and style, the log's lines as they are in the
file (keyframes and deltas; the script rebuilds every tick) and the annotated overview as
a data URL, so it opens from disk with no server and no network.
"""

from __future__ import annotations

import base64
import html
import json
from collections.abc import Sequence
from importlib import resources
from pathlib import Path

from bt_insert.errors import InputError
from bt_insert.inputs import MAX_LOG_BYTES, read_text
from bt_insert.output_dir import prepare_dir, write_text
from bt_insert.status.ticklog import decode_lines

_SCRIPTS = (
    "py_trees_js/jquery-3.4.1.min.js",
    "py_trees_js/lodash-4.17.11.min.js",
    "py_trees_js/backbone-1.4.0.js",
    "py_trees_js/graphlib-2.1.7.min.js",
    "py_trees_js/dagre-0.8.4.min.js",
    "py_trees_js/joint-3.0.4.min.js",
    "py_trees_js/py_trees-0.6.js",
    "viewer.js",
)
_STYLES = ("py_trees_js/joint-3.0.4.min.css", "py_trees_js/py_trees-0.6.css", "viewer.css")


def _static(name: str) -> str:
    return (resources.files("bt_insert.viewer") / "static" / name).read_text(encoding="utf-8")


def _script_safe(text: str) -> str:
    """JSON that cannot close (``</script>``) or hide (``<!--``) the script element it
    sits in, and stays the same JSON.

    In JSON text ``<``, ``>`` and ``&`` occur only inside strings, where their ``\\u``
    escapes mean the same characters; the HTML parser then sees none of them.
    """
    return text.replace("<", "\\u003c").replace(">", "\\u003e").replace("&", "\\u0026")


def render_page(
    lines: Sequence[str],
    *,
    title: str,
    overview_png: bytes | None = None,
    live: bool = False,
) -> str:
    """The viewer page.

    Args:
        lines: Tick-log lines (JSON text), keyframes and deltas, in order.
        title: Shown in the header and the browser tab.
        overview_png: The annotated overview image, if any.
        live: Stream further lines from ``events`` (Server-Sent Events) on the page's server.

    Returns:
        The HTML document.
    """
    config = {
        "live": live,
        "overview": (
            "data:image/png;base64," + base64.b64encode(overview_png).decode("ascii")
            if overview_png
            else None
        ),
    }
    records = "[" + ",".join(line.strip() for line in lines if line.strip()) + "]"
    styles = "\n".join(f"<style>\n{_static(name)}\n</style>" for name in _STYLES)
    scripts = "\n".join(f"<script>\n{_static(name)}\n</script>" for name in _SCRIPTS)
    name = html.escape(title)
    return f"""<!doctype html>
<html>
<head>
<meta charset="utf-8">
<title>{name}</title>
{styles}
</head>
<body>
<div id="bt-header">
  <span class="title">{name}</span>
  <span id="bt-tick">no ticks yet</span>
  <span id="bt-time"></span>
  <span id="bt-status"></span>
  <span id="bt-phase"></span>
  <span id="bt-live"></span>
  <button id="bt-default-view" type="button"
    title="close again what was opened, back to the running branch">default view</button>
</div>
<div id="bt-canvas-box"><div id="canvas"></div></div>
<div id="bt-side">
  <h2>Overview</h2>
  <img id="bt-overview" alt="annotated overview">
  <div id="bt-overview-missing"><i>no overview captured yet</i></div>
  <h2>Blackboard</h2>
  <div id="bt-blackboard"><i>empty</i></div>
</div>
<div id="bt-footer">
  <div id="bt-markers"></div>
  <input id="bt-slider" type="range" min="0" max="0" value="0">
  <span id="bt-span"></span>
</div>
<script type="application/json" id="bt-config">{_script_safe(json.dumps(config))}</script>
<script type="application/json" id="bt-log">{_script_safe(records)}</script>
{scripts}
</body>
</html>
"""


def write_page(log: Path, out: Path | None = None) -> Path:
    """Writes the replay page of a tick log.

    Args:
        log: The ``ticks.jsonl`` file; ``overview.png`` beside it is included if present.
        out: The page to write (default: ``view.html`` beside the log).

    Returns:
        The written page.

    Raises:
        InputError: If the log cannot be read or a line is bad (file and line named).
    """
    log = Path(log)
    lines = read_text(log, max_bytes=MAX_LOG_BYTES).splitlines()
    if sum(1 for _ in decode_lines(lines, source=str(log))) == 0:
        raise InputError(f"{log}: empty log")
    overview = log.parent / "overview.png"
    target = Path(out) if out is not None else log.parent / "view.html"
    page = render_page(
        lines,
        title=f"bt-insert: {log.parent.name}/{log.name}",
        overview_png=overview.read_bytes() if overview.is_file() else None,
    )
    return write_text(prepare_dir(target.parent) / target.name, page)
