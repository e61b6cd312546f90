"""The flight: the plan, the safety monitor, observation, actions and the state machine.

Each its own module; import from them (``offboard.mission.fsm`` is the machine).
"""
