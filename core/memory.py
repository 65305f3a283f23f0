"""Keeping glibc's heap pages between the build's and the search's temporaries."""

import numpy as np

# glibc's malloc hands the free memory at the top of its heap back to the system once
# more than twice its mmap threshold lies there, and raises that threshold (from 128 kB,
# up to 32 MB) to the largest mmapped block freed. The build and search loops allocate
# and free temporaries of some hundred kB by the thousand: with the starting threshold
# their pages went back and forth, and faulting them in again took a fifth of the time
# at 4k triangles (builds and near queries; 2-10% at 62k). Freeing one untouched 31 MB
# block first, as any process that once held such an array has done, lets them reuse
# the heap's pages. Elsewhere (other allocators, or thresholds set by mallopt) it is a
# free allocation of untouched memory.
_SETTLING_BYTES = 31 << 20


_allocator_settled = False


def settle_allocator():
    global _allocator_settled
    if not _allocator_settled:
        np.empty(_SETTLING_BYTES, dtype=np.uint8)  # freed at once
        _allocator_settled = True
