"""Online analysis: the worker that runs the detectors over stored batches, and the read-back API.

``assembly`` turns stored chunks into the detectors' stream (runs of contiguous data),
``service`` holds the worker step, the baseline reset and the health and fault queries,
``repository`` their SQL, ``worker`` the loop (in ``ridewatch serve`` or ``ridewatch worker``),
``endpoints`` the HTTP routes, ``demo`` the ``ridewatch demo`` drive.
"""
