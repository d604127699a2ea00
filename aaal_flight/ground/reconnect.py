"""What both ends of the ground link do when the broker goes away: back off, and know when not to.

:class:`Backoff` is the reconnect policy of the link (``reconnect_min_s`` doubling up to
``reconnect_max_s``, each wait drawn in [50 %, 100 %] of the current step so that a fleet of
clients does not reconnect in lockstep). :func:`refused_for_good` tells a broker that refuses
*us* (bad credentials, not authorised) from a broker that is merely not there: retrying the
former only hammers the broker and hides the real problem from the operator.
"""

from __future__ import annotations

import random
from dataclasses import dataclass, field

from aiomqtt.exceptions import MqttConnectError  # not re-exported by aiomqtt 2.x
from paho.mqtt.reasoncodes import ReasonCode

# CONNACK refusals that the same request will get again, however long we wait. MQTT 3.1.1
# return codes (paho < 2 passes them as int) and the MQTT 5 reason codes paho 2 maps them to.
# "Server unavailable" (3 / 136) and "server busy" (137) are left out: those do heal.
_REFUSED_FOR_GOOD_RC = {
    1,  # unacceptable protocol version
    2,  # identifier rejected
    4,  # bad user name or password
    5,  # not authorised (what mosquitto answers a wrong password with)
}
_REFUSED_FOR_GOOD_REASON = {
    0x84,  # unsupported protocol version
    0x85,  # client identifier not valid
    0x86,  # bad user name or password
    0x87,  # not authorized
    0x8A,  # banned
    0x8C,  # bad authentication method
}


def refused_for_good(exc: BaseException) -> bool:
    """True when ``exc`` is the broker's CONNACK refusing these credentials or this client.

    A refused TCP connection, a timeout or a dropped session is not: the broker may come back.
    """
    if not isinstance(exc, MqttConnectError):
        return False
    rc = exc.rc
    if isinstance(rc, ReasonCode):
        return rc.value in _REFUSED_FOR_GOOD_REASON
    return rc in _REFUSED_FOR_GOOD_RC


@dataclass
class Backoff:
    """Exponential backoff with jitter: ``delay()`` after each failure, ``reset()`` on success
    (or ``session_ended()``, which resets only after a session that stayed up)."""

    min_s: float
    max_s: float
    rng: random.Random = field(default_factory=random.Random)
    _step_s: float = field(init=False)

    def __post_init__(self) -> None:
        self._step_s = self.min_s

    @property
    def step_s(self) -> float:
        """The current step before jitter (what the next ``delay()`` is drawn below)."""
        return self._step_s

    def reset(self) -> None:
        """A connection succeeded: the next failure waits ``min_s`` again."""
        self._step_s = self.min_s

    def session_ended(self, up_s: float, stable_s: float) -> None:
        """A session that was up ``up_s`` ended: reset only if it lasted ``stable_s``.

        A CONNACK alone is no proof that the broker is healthy: one that accepts then drops
        at once (overloaded, a proxy or ACL plugin failing) would otherwise be hammered
        every ``min_s``. Only a session that held for a while earns a fresh start.
        """
        if up_s >= stable_s:
            self.reset()

    def delay(self) -> float:
        """The wait before the next attempt (in [step/2, step]); doubles the step, up to max."""
        wait = self._step_s * (0.5 + 0.5 * self.rng.random())
        self._step_s = min(2.0 * self._step_s, self.max_s)
        return wait
