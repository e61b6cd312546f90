"""The runtime around the pure core: the loop (:mod:`.runner`) and its small pieces, the
round-trip probe (:mod:`.latency`), setpoint encoding (:mod:`.setpoints`), the flight log
with streaming statistics (:mod:`.flightlog`) and the status line (:mod:`.status`). Only
this package (and the CLIs) reads a real clock in the app."""
