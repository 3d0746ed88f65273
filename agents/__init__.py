"""What a vehicle decides: detector, fusion, helper selection, resource allocation, behaviour."""

import mavsim  # noqa: F401  (sets OMP_WAIT_POLICY before any torch import, see mavsim/__init__)
