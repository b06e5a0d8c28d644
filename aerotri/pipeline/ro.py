"""``aerotri ro``: the relative orientation of every model of a block (or of the ones
asked for), with the block's image precision as default.  No file access, no printing."""

from __future__ import annotations

from dataclasses import fields, replace

from aerotri.block import Block
from aerotri.errors import AerotriError
from aerotri.relative import ROOptions
from aerotri.relative.block import BlockRO, orient_block


def ro_options_for(block, strip_id=None, options: ROOptions | None = None,
                   **changes) -> ROOptions:
    """``options`` (default ``ROOptions()``) with ``changes`` to its fields, and the image
    precision of the block's camera (of the strip's first photo) unless ``sigma_mm`` is among
    the changes.  The one way every entry point turns RO options into ``ROOptions``."""
    bad = sorted(set(changes) - {f.name for f in fields(ROOptions)})
    if bad:
        raise TypeError(f"unknown relative orientation option(s) {', '.join(bad)}; valid: "
                        + ", ".join(f.name for f in fields(ROOptions)))
    base = options if options is not None else ROOptions()
    if "sigma_mm" not in changes and options is None:
        try:
            photos = block.strip(strip_id).photos if strip_id is not None else block.photos
        except KeyError as e:           # names the strips there are
            raise AerotriError(str(e.args[0]), code="block.unknown_strip") from None
        if photos:
            changes["sigma_mm"] = block.camera_of(photos[0]).sigma_mm
    return replace(base, **changes) if changes else base


def orient_models(block: Block, ro: ROOptions | None = None, *, strip: str | None = None,
                  pair: tuple[str, str] | None = None, **changes) -> BlockRO:
    """Relative orientation of the models of ``block``.

    Parameters
    ----------
    block : Block
    ro : ROOptions, optional
        Default ``ROOptions()`` with the camera's image precision, with ``changes`` to its
        fields (:func:`ro_options_for`).
    strip : str, optional
        Only the models of this strip.
    pair : (str, str), optional
        Only the model of these two photos.

    Returns
    -------
    BlockRO
        One :class:`aerotri.relative.block.ModelRO` per model, in strip and flight order;
        a failed model says why (``ModelRO.result.reason``) and the others carry on.
    """
    return orient_block(block, ro_options_for(block, strip, ro, **changes), strip=strip,
                        pair=pair)
