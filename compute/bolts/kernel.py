"""numba kernel for the bolt stage: which full-resolution points lie in wanted grid cells.
One pass over the (tens of millions of) points with no (M, 3) temporaries; the plain numpy
path is ``compute.bolts.roi.near_cells_mask_reference``."""
import numba as nb
import numpy as np


@nb.njit(cache=True)
def cells_in_table(xyz, lo, cell, pad, dims, table):
    """Mask (M,): the point's cell key (floor((xyz - lo) / cell) + pad, linearised over
    dims) is set in ``table`` (bool, prod(dims))."""
    out = np.zeros(xyz.shape[0], dtype=np.bool_)
    for i in range(xyz.shape[0]):
        a = np.int64(np.floor((xyz[i, 0] - lo[0]) / cell)) + pad
        b = np.int64(np.floor((xyz[i, 1] - lo[1]) / cell)) + pad
        c = np.int64(np.floor((xyz[i, 2] - lo[2]) / cell)) + pad
        out[i] = table[(a * dims[1] + b) * dims[2] + c]
    return out
