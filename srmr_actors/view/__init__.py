"""The live view (docs/DESIGN.md §7): ``feed`` (the world's lattice frames, published only while a
viewer subscribes), ``state`` (what a viewer knows of a run, pure) and ``server`` (``srmr view``: a
loopback web page over aiohttp, fed live over Zenoh or from a trace file). The page's files are in
``static/`` and load nothing from elsewhere."""
