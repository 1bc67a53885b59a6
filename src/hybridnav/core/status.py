"""The one status-code table of the core kernels.

Every kernel of :mod:`hybridnav.core` that can refuse its input returns one of these integers
(0 is success) and leaves its state untouched unless it returns ``STATUS_OK``; the host names
them with :data:`STATUS_NAMES` (``STATUS_NAMES[code]``) when it counts rejections.  Portable
(no imports at all).
"""

STATUS_OK = 0
STATUS_NONFINITE_INPUT = 1  # a NaN or infinity among the inputs
STATUS_NOT_POSITIVE_DEFINITE = 2  # a matrix to factorise (S, P) is not positive definite
STATUS_NONFINITE_RESULT = 3  # the result overflowed or became NaN: not committed
STATUS_BAD_DT = 4  # a step length that is not a finite number > 0
STATUS_BAD_VARIANCE = 5  # a measurement variance that is not > 0
STATUS_BAD_SIZE = 6  # a measurement or state size out of range (m < 1, m > n, n not 15/17/21/23 or 16/18/22/24)
STATUS_BAD_MEASUREMENT_INDEX = 7  # a selected state index out of range or repeated
STATUS_GATE_REJECTED = 8  # the innovation failed the chi-square gate (nothing changed)

#: ``STATUS_NAMES[code]``: the reason a host counts a refused call under.
STATUS_NAMES = (
    "ok",
    "nonfinite_input",
    "not_positive_definite",
    "nonfinite_result",
    "bad_dt",
    "bad_variance",
    "bad_size",
    "bad_measurement_index",
    "rejected",
)


def status_name(code):
    """The name of a status code (``"status_<n>"`` for a code outside the table)."""
    if 0 <= code < len(STATUS_NAMES):
        return STATUS_NAMES[code]
    return "status_%d" % code
