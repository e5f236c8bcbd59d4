"""The participant's browser's own clock, for the decision times: a hidden widget (anywidget: its
front-end is the ES module below, shipped with the page, no CDN) that reports to the kernel

- ``shown``: when both storyboards of question ``n`` have been drawn on the participant's screen
  (the page's state says question ``n``, both pictures are loaded, decoded and visible, and two
  animation frames have passed, so they were painted), after the kernel asked it to watch for ``n``;
- ``clicked``: when an answer button was clicked (a capture listener, so the report leaves the
  browser before the button's own click message, and the kernel has it when it saves the answer).

Each is ``Date.now()`` of the browser, in ms since the epoch. It also takes the focus off an
answer button once it is clicked, so that no outline is carried over to the next question, and
holds the page's style sheet (:data:`PAGE_CSS`).
"""

from __future__ import annotations

import functools
from collections.abc import Callable

WATCH_S = 120  # how long the browser looks for a question's storyboards before it gives up (no report: null)

ESM = """
const state = () => document.querySelector('span.page-state');
const visible = (e) => e.offsetParent !== null && e.getBoundingClientRect().width > 0;
function render({ model, el }) {
  const onClick = (event) => {
    const button = event.target.closest ? event.target.closest('.answer-button') : null;
    if (!button || button.disabled) return;
    const s = state();
    if (s && s.dataset.step === 'query') model.send({ event: 'clicked', query: Number(s.dataset.query), at: Date.now() });
    setTimeout(() => button.blur(), 0);
  };
  document.addEventListener('click', onClick, true);
  const watch = (query) => {
    const until = performance.now() + %(watch_ms)d;
    const look = async () => {
      const s = state();
      const pictures = [...document.querySelectorAll('img.query-storyboard')].filter(visible);
      if (s && s.dataset.step === 'query' && Number(s.dataset.query) === query && pictures.length === 2
          && pictures.every((p) => p.complete && p.naturalWidth > 0)) {
        await Promise.all(pictures.map((p) => p.decode().catch(() => null)));
        requestAnimationFrame(() => requestAnimationFrame(() => model.send({ event: 'shown', query, at: Date.now() })));
      } else if (performance.now() < until) {
        requestAnimationFrame(look);
      }
    };
    requestAnimationFrame(look);
  };
  model.on('msg:custom', (message) => { if (typeof message.watch === 'number') watch(message.watch); });
  return () => document.removeEventListener('click', onClick, true);
}
export default { render };
""" % {"watch_ms": WATCH_S * 1000}

# Why each rule: the answer buttons keep no focus ring after a click (an anchoring cue on the next
# question), but keep the keyboard's; Voilà's own margins are kept small so the page fits 1366x768.
PAGE_CSS = """
.answer-button:focus:not(:focus-visible) { outline: none !important; box-shadow: none !important; }
.answer-button:focus { outline: none; }
.answer-button:focus-visible { outline: 2px solid #1a5276; }
"""


def browser_clock(report: Callable[[str, int, float], None]):
    """The hidden widget; ``report(event, query, epoch_ms)`` is called for each report of the
    browser (``event`` ``shown`` or ``clicked``); a malformed message is dropped. Send it
    ``{"watch": n}`` (:func:`watch`) once question ``n`` is built."""
    clock = _clock_class()(layout={"display": "none"})

    def received(_widget, content, _buffers) -> None:
        if isinstance(content, dict) and content.get("event") in ("shown", "clicked") \
                and isinstance(content.get("query"), int) and isinstance(content.get("at"), (int, float)):
            report(content["event"], content["query"], float(content["at"]))

    clock.on_msg(received)
    return clock


@functools.cache
def _clock_class():
    import anywidget  # the widget's front-end is anywidget's (a JupyterLab extension Voilà loads from this environment)

    class BrowserClock(anywidget.AnyWidget):
        _esm = ESM
        _css = PAGE_CSS

    return BrowserClock


def watch(clock, query: int) -> None:
    """Ask the browser to report when question ``query``'s storyboards are on screen."""
    clock.send({"watch": int(query)})
