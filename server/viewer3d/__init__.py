"""The 3D view of the orthosis walking (Viser), served through the API behind the login (DESIGN.md §6).

``poses`` turns one telemetry sample into segment poses; ``scene.OrthosisScene`` owns a loopback-only
``viser.ViserServer`` and moves its nodes (live, from the hub, or replaying a recording);
``scene.Viewer3D`` keeps one scene per session (so no screen ever shows another session's patient),
started on first use and closed when unwatched (``lifetime``); ``proxy`` serves Viser's client build and
relays its WebSocket so that the browser only ever talks to the authenticated API.
"""
