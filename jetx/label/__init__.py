"""People in the loop: browser labelling sessions and the human annotator of the online loop.

* `jetx.label.queue`: which pair an annotator sees next (pure functions, no I/O);
* `jetx.label.answers`: reading and writing answers in a run store (one transaction each), and the
  hand-over between the online loop and the labelling sessions while the loop waits for people;
* `jetx.label.human`: `HumanAnnotator`, the online loop's annotator that waits for those answers;
* `jetx.label.session`: `jetx label`'s session, one page per annotator behind `jetx.label.proxy`, a small
  token-checking reverse proxy; each page is a `jetx.label.app.LabelApp` (the viser web app) that shows
  `jetx.label.queue_state`'s next pair as `jetx.label.pair_view` draws it;

Comparing the experts who labelled a run (`jetx experts`) is a read-only analysis: `jetx.explain.experts`.

See docs/labelling.md.
"""
