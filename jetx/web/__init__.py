"""The web layer shared by `jetx view` and `jetx label`: who may talk to their browser pages.

* `jetx.web.net`: the one loopback rule (`is_loopback`), the free-port check and the URLs printed;
* `jetx.web.guard`: the same-origin rules (pure): a request's `Host` must name the address it reached,
  its `Origin`, when present, must be this server's own;
* `jetx.web.frames`: websocket frames from the browser, read one message at a time, and the check that
  a message is one the viser client sends (anything else is dropped with one log line);
* `jetx.web.proxy`: `GuardedProxy`, the only listener: it applies the guard to every request and
  websocket upgrade, routes it (subclasses add tokens) and relays it to a backend;
* `jetx.web.backend`: a viser server listening on a Unix socket in a private folder, so only this
  process (the proxy) reaches it.

See docs/security.md.
"""
