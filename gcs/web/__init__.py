"""The live web view of the ground station (docs/web.md): an aiohttp server on the daemon's own
asyncio loop serving the operator page, the vehicles' state as JSON, the received camera as
MJPEG with the vision's overlays, and a WebSocket of state and events that also takes the
operator's commands.

* `gcs.web.address` -- the ``web`` address and token rules (no aiohttp: the config loader
  checks them before anything starts);
* `gcs.web.snapshot` -- the JSON state of one vehicle, read from the daemon, with no I/O;
* `gcs.web.overlay` -- a camera frame with the blobs, bearing lines, estimates and the
  behaviour's reason drawn on it, as JPEG;
* `gcs.web.mjpeg` -- the camera streams: the newest overlaid frame of each watched camera;
* `gcs.web.server` -- the server itself (`WebServer`), its endpoints and its clients' queues;
* ``static/`` -- the page (hand-written HTML, CSS and JavaScript: no library, no CDN).

Nothing here imports the simulator: what only a simulation knows (the true obstacles) comes in
as a `gcs.web.snapshot.WebScene` from the harness.
"""
