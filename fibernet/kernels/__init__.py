"""Pure ``@njit`` kernels over the flat arrays of :class:`fibernet.network.Network`.

Every kernel takes preallocated outputs, allocates nothing on the hot path and is
gather-style, so its result does not depend on the number of threads.
"""
