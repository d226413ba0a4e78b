"""The exceptions of dvanet. Messages are the C++ library's (they name the file, key, option,
shape or device limit concerned)."""


class Error(Exception):
    """Root of every error dvanet raises."""


class InputError(Error, ValueError):
    """Bad input: an array of the wrong dtype / shape / size, a missing or corrupt file, an
    invalid option (dvanet_cl exits with 2 on these)."""


class WeightsError(InputError):
    """A weights file that cannot be used: hostile, truncated, corrupt, or with the wrong keys or
    shapes. The reader never executes anything from the file."""


class DeviceError(Error, RuntimeError):
    """The OpenCL runtime or the device failed, or a device limit would be exceeded (dvanet_cl
    exits with 3 on these)."""


class ClError(DeviceError):
    """A failing OpenCL call: .call (the API function), .status (its return code), .status_name
    ("CL_OUT_OF_RESOURCES"), .where (the layer and shapes concerned)."""

    call: str = ""
    status: int = 0
    status_name: str = ""
    where: str = ""


class BuildError(DeviceError):
    """A kernel program that failed to build; .log is the device compiler's build log."""

    log: str = ""


class DeviceLimitError(DeviceError):
    """A request above a device limit (buffer size, total memory, work-group size)."""


class OutputError(Error, OSError):
    """A file that could not be written (nothing half-written is left behind)."""


class BusyError(Error, RuntimeError):
    """One Model entered from two threads at once (use one Model per thread)."""


class DeviceIndexError(InputError, DeviceError):
    """Model(device=N) where no device N exists: both an InputError (dvanet_cl exits with 2 on it)
    and a DeviceError."""
