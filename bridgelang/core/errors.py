"""The exceptions that mean something to the harness, as opposed to a bug.

- ``Refusal``: the policy cannot do what the instruction asks (the reference policy's grammar has
  no such verb, or names an object the scene lacks). The episode is a failure with status
  ``refused`` and the reason; it is not a harness error and does not count in the error-rate gate.
- ``BackendUnavailable``: a policy or planner backend is not there (a dead server, a missing
  model). Raised by ``health()`` at the start of a run, so a run does not start only to turn
  every episode into an error.
"""


class Refusal(Exception):
    """The policy declines the instruction; the message says why."""


class BackendUnavailable(RuntimeError):
    """A backend failed its health check; the message names it and what to do."""


class StoreError(OSError):
    """A run's file could not be written (a full disk, a folder that is not writable): the message
    names the path and the cause, and says what state the file was left in."""
