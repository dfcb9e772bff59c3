"""What each face of a result is: the one table of face kinds shared by the sewing stages and the outputs."""

from __future__ import annotations

import enum

__all__ = ["FaceKind"]


class FaceKind(enum.IntEnum):
    """Kind of a face of the sewn mesh (the values stored in ``face_kind`` arrays and ``face_kind.npy``).

    ``BODY``: kept from the input body; ``MASK``: the reshaped template mask
    (with the caps of its inner pockets); ``BRIDGE``: a bridge triangle
    between a CP and a shore (paper III-C, Fig. 4); ``FILL``: a hole-filling
    triangle (paper III-C), including faces re-filled by the repair step.
    """

    BODY = 0
    MASK = 1
    BRIDGE = 2
    FILL = 3
