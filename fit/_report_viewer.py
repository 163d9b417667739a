"""The live rig in the fit report: ``shadingrig view``'s page inside ``report.html``, the report still one file.

The viewer page (``shadingrig.render._viewer.viewer_html``, with the job: its keyframes' paintings over
their views) goes into an ``<iframe srcdoc>``, so its script, styles and data stay apart from the
report's. On a wide screen the frame stays at the right of the window while the keyframes scroll by,
next to each key's painting, fit and difference; each key's section gets a "live" button that takes the
viewer to that key's camera and light (a ``postMessage`` the viewer answers with ``goToKey``).
"""

from __future__ import annotations

import html
import json
from collections.abc import Sequence

LIVE_CSS = """
.sr-live{background:#15171c;border:1px solid #ccc;border-radius:6px;overflow:hidden;margin:12px 0}
.sr-live iframe{display:block;width:100%;height:100%;border:0}
.sr-live-bar{font-size:12px;color:#ddd;padding:3px 8px;background:#1d2027}
@media (min-width:1100px){
  body.sr-has-live{margin-right:calc(min(46vw,760px) + 36px)}
  .sr-live{position:fixed;right:16px;top:16px;width:min(46vw,760px);height:min(62vh,560px);margin:0;z-index:5}
}
@media (max-width:1099px){.sr-live{height:480px}}
button.sr-go{margin-left:8px;font-size:12px;cursor:pointer}
"""
"""The frame's styles: fixed at the right on wide screens, in the flow on narrow ones."""

_SCRIPT = """
(function () {
  var names = %s, frame = document.getElementById("sr-live-frame");
  document.body.classList.add("sr-has-live");
  document.querySelectorAll("section.key h3").forEach(function (h) {
    var name = h.textContent;
    if (names.indexOf(name) < 0) return;
    var b = document.createElement("button");
    b.className = "sr-go"; b.textContent = "live: go to this key";
    b.addEventListener("click", function () {
      frame.contentWindow.postMessage({shadingrigKey: name}, "*");
      if (window.innerWidth < 1100) frame.scrollIntoView({behavior: "smooth"});
    });
    h.appendChild(b);
  });
})();
"""


def live_section(viewer_page: str, key_names: Sequence[str]) -> str:
    """The report's live rig: ``viewer_page`` (a whole viewer page) in a frame, and the script that puts a
    "go to this key" button on each keyframe's section whose name is in ``key_names``."""
    names = json.dumps(list(key_names)).replace("<", "\\u003c")
    return (
        f"<style>{LIVE_CSS}</style>"
        '<div class="sr-live" id="sr-live"><div class="sr-live-bar">the rig, live: drag the light sphere, orbit the '
        "picture; a key's button below brings its camera and light (see docs/viewer.md)</div>"
        f'<iframe id="sr-live-frame" title="the rig, live" srcdoc="{html.escape(viewer_page, quote=True)}" '
        'style="height:calc(100% - 22px)"></iframe></div>'
        f"<script>{_SCRIPT % names}</script>"
    )


def report_viewer(rig, mesh, job) -> str:
    """The viewer page for a fit's report: the fitted ``rig`` on ``mesh``, the ``job``'s paintings at their keys."""
    from shadingrig.render import viewer_html

    return viewer_html(rig, mesh, job=job, title=rig.name)
