"""The 3D view of the orthosis walking (Viser), served through the API behind the login (DESIGN.md §6).

``poses`` turns one telemetry sample into segment poses; ``scene.OrthosisScene`` owns a loopback-only
``viser.ViserServer`` and moves its nodes (live, from the hub, or replaying a recording);
``scene.Viewer3D`` is the app's lazy holder; ``proxy`` serves Viser's client build and relays its
WebSocket so that the browser only ever talks to the authenticated API.
"""
