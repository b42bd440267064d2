"""The errors a driver raises. Every one of them latches a fault on its device."""


class DeviceError(Exception):
    """Base of every driver error."""


class DeviceTimeout(DeviceError):
    """The device did not answer within the command's timeout."""


class DeviceDisconnected(DeviceError):
    """The port could not be opened, or the connection dropped."""


class ProtocolError(DeviceError):
    """A reply that does not parse: garbled bytes, wrong framing."""


class DeviceReportedError(DeviceError):
    """The device answered with its own error reply."""


class NotReady(DeviceError):
    """A motion command while the device is not homed, faulted or disconnected."""


class MotionDropped(NotReady):
    """A motion command dropped at its gate: an e-stop, a fault or a halt came first."""


class LimitError(ValueError):
    """A command outside the device's limits or the arm's workspace, refused before sending.

    Not a DeviceError: a refused command changes nothing and latches no fault.
    """
