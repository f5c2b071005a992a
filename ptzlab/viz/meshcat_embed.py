"""A Meshcat page embedded once in a notebook, and small updates that move what it shows.

A Meshcat scene exported as a self-contained page carries the viewer's JavaScript (~0.85 MB) with its
scene; embedding it again after every change of a pose would grow a notebook by that much each time.
Instead :func:`embed_html` embeds the page once in an ``<iframe srcdoc>`` marked with a scene id, and
:func:`update_html` is a hidden iframe (a few hundred bytes for a pose) whose script, run by the browser
on the same page, hands Meshcat's own commands to the marked viewer (``viewer.handle_command_bytearray``)
and leaves them on the parent page, where the viewer picks the latest up when it (re)loads. Both iframes
are same-origin with the page that holds them (a notebook, a static HTML export); a page that sandboxes
them keeps the viewer as it was embedded.

The commands are msgpack bytes as :meth:`ptzlab.viz.meshcat_view.RoomScene.commands` makes them.
"""

from __future__ import annotations

import base64
import json
import uuid

#: The attribute that marks a viewer iframe :func:`update_html` may update, and the page-wide store of the
#: latest update per scene (a global of the page holding the iframes).
SCENE_ATTRIBUTE = "data-ptzlab-scene"
UPDATE_STORE = "__ptzlab_meshcat_updates"
#: Milliseconds after a viewer page's load at which it applies the latest stored update (twice: its own
#: scene commands are fetched asynchronously and must not land after the update).
APPLY_DELAYS_MS = (250, 1500)

_DECODE_JS = "function(b){var s=atob(b),a=new Uint8Array(s.length);for(var i=0;i<s.length;i++)a[i]=s.charCodeAt(i);return a;}"


def new_scene_id() -> str:
    """A fresh id marking one embedded viewer (unique across the notebooks of one browser page).

    Lesson 4 §3.
    """
    return uuid.uuid4().hex[:16]


def _check_scene_id(scene_id: str) -> str:
    if not isinstance(scene_id, str) or not scene_id.isalnum():
        raise ValueError(
            f"scene_id must be a non-empty string of letters and digits, got {scene_id!r}"
        )
    return scene_id


def _escape_srcdoc(page: str) -> str:
    return page.replace("&", "&amp;").replace('"', "&quot;")


def embed_html(html: str, height: int = 420, scene_id: str | None = None) -> str:
    """Wrap a full HTML page in an ``<iframe srcdoc>`` of ``height`` pixels (quotes and & escaped).

    With ``scene_id`` the iframe carries :data:`SCENE_ATTRIBUTE` and the page (a Meshcat viewer's) gets a
    script that, once loaded, applies the latest :func:`update_html` for that id found on the parent page.

    Lesson 4 §4.
    """
    marker = ""
    if scene_id is not None:
        scene_id = _check_scene_id(scene_id)
        marker = f' {SCENE_ATTRIBUTE}="{scene_id}"'
        store = f"window.parent.{UPDATE_STORE}"
        script = (
            "<script>(function(){var decode="
            + _DECODE_JS
            + ";function apply(){try{var s="
            + store
            + ";var c=s&&s['"
            + scene_id
            + "'];if(c&&window.viewer)c.forEach(function(b){"
            "viewer.handle_command_bytearray(decode(b));});}catch(e){}}"
            "window.addEventListener('load',function(){"
            + "".join(f"setTimeout(apply,{int(ms)});" for ms in APPLY_DELAYS_MS)
            + "});})();</script>"
        )
        html = (
            html.replace("</body>", script + "</body>", 1) if "</body>" in html else html + script
        )
    return (
        f'<div style="height: {int(height)}px; width: 100%; overflow: hidden; resize: both">'
        f'<iframe srcdoc="{_escape_srcdoc(html)}"{marker} style="width: 100%; height: 100%; border: none">'
        f"</iframe></div>"
    )


def update_html(scene_id: str, commands) -> str:
    """A hidden iframe that sends ``commands`` to the viewer embedded with ``scene_id`` on the same page.

    Parameters
    ----------
    scene_id : str
        The id the viewer was embedded with (:meth:`ptzlab.viz.meshcat_view.RoomScene.iframe_html`).
    commands : sequence of bytes
        Meshcat messages (:meth:`ptzlab.viz.meshcat_view.RoomScene.commands`).

    Returns
    -------
    str
        HTML of a zero-size ``<iframe srcdoc>``, about 1.4 x the commands' bytes plus 0.7 kB. Its script
        stores the commands on the parent page (the viewer applies the latest when it loads) and applies
        them at once to every loaded viewer with that id. A page that forbids the frames to reach each
        other (a sandbox) leaves the viewer as it was embedded.

    Lesson 4 §3.
    """
    scene_id = _check_scene_id(scene_id)
    encoded = json.dumps([base64.b64encode(bytes(c)).decode("ascii") for c in commands])
    script = (
        "<script>(function(){var decode="
        + _DECODE_JS
        + ";var id='"
        + scene_id
        + "',c="
        + encoded
        + ";try{var p=window.parent;(p."
        + UPDATE_STORE
        + "=p."
        + UPDATE_STORE
        + "||{})[id]=c;"
        "p.document.querySelectorAll('iframe["
        + SCENE_ATTRIBUTE
        + "=\\''+id+'\\']').forEach(function(f){"
        "var w=f.contentWindow;if(w&&w.viewer&&w.document.readyState==='complete')c.forEach(function(b){"
        "w.viewer.handle_command_bytearray(decode(b));});});}catch(e){}})();</script>"
    )
    return (
        f'<iframe srcdoc="{_escape_srcdoc("<!DOCTYPE html><html><body>" + script + "</body></html>")}" '
        f'style="width: 0; height: 0; border: none; display: block" aria-hidden="true"></iframe>'
    )
