"""Feetech STS serial bus servos (STS3215): packets, control table and an asyncio bus.

Apart from any robot: an arm or a pan-tilt head is a device that holds a ``FeetechBus``
and the ids of its servos."""
