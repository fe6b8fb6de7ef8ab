"""``sbd run dashboard``: the live web page of a session (arena, mode, matches, joints, teaching buttons).

``state`` is the pure bookkeeping (what the page shows), ``server`` the HTTP/SSE server (no Zenoh), ``service``
wires them to the bus; ``static/`` holds the page (one HTML file and one JS file, no build step).
"""
