"""Painted maps: textures read through OpenImageIO and sampled at fur roots, vectorised.

``maps.sampling``  the math, plain numpy: texel addressing with ``st`` (0, 0) at the image's
                   lower-left, bilinear filtering between texel centres, the wrap modes, sRGB
                   decoding, UDIM tile numbers. Testable without any image file.
``maps.texture``   one ``UsdUVTexture`` as data (:class:`~fertility_usd.maps.texture.TextureSpec`)
                   and its image(s) (:class:`~fertility_usd.maps.texture.Texture`): OpenImageIO
                   at this edge only, headers read up front, pixels of a UDIM tile only when a
                   lookup falls on it.
``maps.field``     a texture over a skin: the value at ``(triangle, barycentrics)`` through the
                   skin's UV corners (a function of the roots alone, so it works on any subset).

Nothing here imports ``pxr``: the UsdShade side (connections, asset paths) is
``fertility_usd.usd.shading``.
"""
