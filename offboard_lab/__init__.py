"""The ground side around the app: the full ``offboard`` CLI, the demo, the fault relay
and the plots. May import ``offboard`` and ``sitl``; nothing imports it back."""
