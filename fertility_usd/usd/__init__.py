"""Everything that touches USD (``pxr``) lives in this package.

- :mod:`.stage`  opening the input stage (``open_stage``), composition checks
- :mod:`.read`   skin / guides / metadata off a composed stage, as world-space numpy arrays
- :mod:`.write`  the groom layers (fur curves, style mesh, skin cells) and the entry layer
- :mod:`.fur_curves`  a fur prim's hair points back, whatever its curve form (explicit / pinned)
- :mod:`.schema`, :mod:`.validators`  the fertility schema and our own validators

Import the submodules directly (``from fertility_usd.usd import read``); this package does
not import ``pxr`` by itself.
"""
