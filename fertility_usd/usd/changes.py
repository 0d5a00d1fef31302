"""Following a stage as it is edited: change notices, its layer files, reloading them.

``ChangeListener`` collects the prim paths ``Usd.Notice.ObjectsChanged`` reports (resynced or
changed in place); a change of the root alone (layer metadata) is left out. ``layer_files``
lists the files of every layer the stage uses (root, sublayers, references, payloads), and
``reload_layer_files`` reads saved ones again, so their edits reach the stage as notices.
"""

from __future__ import annotations

import os

from pxr import Sdf, Tf, Usd

from fertility_usd.errors import InputError


class ChangeListener:
    """Prim paths changed on ``stage`` since it was made (``changed``, a set of str)."""

    def __init__(self, stage):
        self.changed: set = set()
        self._listener = Tf.Notice.Register(Usd.Notice.ObjectsChanged, self._on_change, stage)

    def _on_change(self, notice, sender):
        for p in notice.GetResyncedPaths():
            self.changed.add(str(p.GetPrimPath()))
        for p in notice.GetChangedInfoOnlyPaths():
            # "/" alone: layer metadata (read again when writing); otherwise a prim or property
            if p != p.absoluteRootPath:
                self.changed.add(str(p.GetPrimPath()))

    def revoke(self) -> None:
        if self._listener is not None:
            self._listener.Revoke()
            self._listener = None


def layer_files(stage) -> list[str]:
    """Real paths of the layer files ``stage`` uses (anonymous layers have none)."""
    out = []
    for layer in stage.GetUsedLayers():
        path = layer.realPath
        if path and os.path.isfile(path):
            out.append(path)
    return out


def reload_layer_files(paths) -> None:
    """Read the layers at ``paths`` again; InputError with USD's message when one does not parse
    (the layer keeps its previous content)."""
    from fertility_usd.usd.stage import _tf_message

    for path in paths:
        layer = Sdf.Layer.Find(path)
        if layer is None:
            continue
        try:
            ok = layer.Reload(force=True)
        except Tf.ErrorException as exc:
            raise InputError(f"{path}: could not be read again: {_tf_message(exc)}") from None
        if not ok:
            raise InputError(f"{path}: could not be read again")
