"""The terminal cockpit: the Textual UI, its local channel to the core, and the process launcher.

* ``protocol``: JSON lines over an ``AF_UNIX`` stream socket (versioned; the default socket path).
* ``server``: the core side, polled from the loop's ``before_read`` hook, non-blocking, bounded.
* ``client``: the UI side (asyncio, in the UI's event loop) and a small blocking client.
* ``state``: the one state object the screens draw, filled by the live link or by a replay.
* ``app``: the Textual app, its screens and widgets (``cockpit.tcss``).
* ``replay_source``: a field log as the source of the same state, with play / pause / speed / seek.
* ``launch``: ``hil sim`` / ``hil run`` / ``hil ui`` / ``hil replay`` / ``hil estop`` entry points.
"""
