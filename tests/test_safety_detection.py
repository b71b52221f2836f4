"""hil.safety.detection: eq. (10) on the tension error."""


import numpy as np

from hil.safety.detection import detect, tension_error


def test_detection_threshold():
    dtau = tension_error(np.array([10.0, 20, 30, 40, 5, 6, 7, 8]), np.array([9.0, 20, 30, 40, 5, 6, 7, 2.9]))
    assert detect(dtau, 5.0) and not detect(dtau, 5.2)
    assert not detect(np.full(8, 5.0), 5.0)          # strictly above (eq. 10)
