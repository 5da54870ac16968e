"""The live fleet: the MAVLink fleet link, mission dispatch, the supervisor that keeps missions
going through faults, the demo and ``ground run``, the processes it starts, the run summary from
the twin's ground truth, signing keys, the fault-injecting link proxy and the stock-GCS driver."""
