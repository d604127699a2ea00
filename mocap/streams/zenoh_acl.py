"""The arena Zenoh router's configuration: user/password authentication and access control.

Zenoh 1.x (https://zenoh.io/docs/manual/access-control) filters messages on a router by
*rules* (message kinds, flows, key expressions, allow/deny), *subjects* (here: usernames from
``transport.auth.usrpwd``) and *policies* tying them together, over a
``default_permission`` for what no policy matches. The router built here denies by default and
allows only:

* the mocap bridge (one user): ``put`` on the pose keys (``<prefix>/*/<suffix>``), ingress;
  subscriber declarations on them reach it (egress), so it sees that someone listens;
* each vehicle (one user per vehicle): declaring a subscriber on the pose keys (ingress) and
  receiving their samples (egress); ``put`` only on its own keys
  (``<vehicle_prefix>/<vehicle_id>/**``), ingress.
* the bridge's status (``<prefix>/_bridges/*/status``, :mod:`mocap.bridges.status`): the
  bridge puts it, vehicles (``aaal mocap-status`` on the companion) read it.
* the app's clock (``<prefix>/_clock``, :mod:`mocap.streams.clock_sync`): a vehicle declares
  the queryable and replies; the bridge queries it. Nobody else may answer the bridge's clock
  query, so a vehicle login cannot move the bridge's capture times unless it is the app.

Anyone without a valid login is refused at the transport (usrpwd); a login used for what its
policy does not allow (a vehicle publishing a carrier pose) is dropped at the router. Pure: the
functions build dictionaries; ``scripts/make_zenoh_router_config.py`` writes the files.
"""

from __future__ import annotations

import json
from dataclasses import dataclass

from mocap.streams.schema import KeyConfig, check_body_name


@dataclass(frozen=True)
class RouterAccounts:
    """Logins of the arena router: the mocap bridge and one per vehicle (user → password)."""

    bridge_user: str
    bridge_password: str
    vehicles: tuple[tuple[str, str], ...]  # (vehicle id = user, password)

    def __post_init__(self) -> None:
        users = [self.bridge_user, *(v for v, _ in self.vehicles)]
        if len(set(users)) != len(users):
            raise ValueError(f"router users must be distinct: {users}")
        for u, p in ((self.bridge_user, self.bridge_password), *self.vehicles):
            check_body_name(u)  # one key chunk: no '/' or wildcards in the vehicle's keys
            if ":" in u:
                raise ValueError(f"user {u!r} may not contain ':' (the dictionary's separator)")
            if not p or "\n" in p:
                raise ValueError(f"password of {u!r} must be a non-empty single line")

    def dictionary(self) -> str:
        """Zenoh's ``dictionary_file`` text: one ``user:password`` line per login."""
        return "".join(f"{u}:{p}\n" for u, p in ((self.bridge_user, self.bridge_password),
                                                 *self.vehicles))


def vehicle_key(vehicle_id: str, vehicle_prefix: str = "aaal/vehicle") -> str:
    """The key expression a vehicle may publish on (all of its own keys)."""
    return f"{vehicle_prefix}/{check_body_name(vehicle_id)}/**"


def access_control(accounts: RouterAccounts, keys: KeyConfig | None = None,
                   vehicle_prefix: str = "aaal/vehicle") -> dict[str, object]:
    """The ``access_control`` section: deny by default, the bridge and vehicles as above."""
    k = keys or KeyConfig()
    poses = k.all_poses_key()
    status, clock = f"{k.prefix}/_bridges/*/status", f"{k.prefix}/_clock"
    rules: list[dict[str, object]] = [
        {"id": "bridge-puts-poses", "permission": "allow", "flows": ["ingress"],
         "messages": ["put"], "key_exprs": [poses]},
        {"id": "bridge-sees-pose-subscribers", "permission": "allow", "flows": ["egress"],
         "messages": ["declare_subscriber"], "key_exprs": [poses]},
        {"id": "vehicle-subscribes-poses", "permission": "allow", "flows": ["ingress"],
         "messages": ["declare_subscriber"], "key_exprs": [poses]},
        {"id": "vehicle-receives-poses", "permission": "allow", "flows": ["egress"],
         "messages": ["put"], "key_exprs": [poses]},
        {"id": "bridge-puts-status", "permission": "allow", "flows": ["ingress"],
         "messages": ["put"], "key_exprs": [status]},
        {"id": "bridge-sees-status-subscribers", "permission": "allow", "flows": ["egress"],
         "messages": ["declare_subscriber"], "key_exprs": [status]},
        {"id": "vehicle-subscribes-status", "permission": "allow", "flows": ["ingress"],
         "messages": ["declare_subscriber"], "key_exprs": [status]},
        {"id": "vehicle-receives-status", "permission": "allow", "flows": ["egress"],
         "messages": ["put"], "key_exprs": [status]},
        {"id": "bridge-sends-clock-query", "permission": "allow", "flows": ["ingress"],
         "messages": ["query"], "key_exprs": [clock]},
        {"id": "bridge-gets-clock-reply", "permission": "allow", "flows": ["egress"],
         "messages": ["reply", "declare_queryable"], "key_exprs": [clock]},
        {"id": "vehicle-serves-clock", "permission": "allow", "flows": ["ingress"],
         "messages": ["declare_queryable", "reply"], "key_exprs": [clock]},
        {"id": "vehicle-gets-clock-query", "permission": "allow", "flows": ["egress"],
         "messages": ["query"], "key_exprs": [clock]},
    ]
    subjects: list[dict[str, object]] = [{"id": "bridge", "usernames": [accounts.bridge_user]}]
    policies: list[dict[str, object]] = [
        {"rules": ["bridge-puts-poses", "bridge-sees-pose-subscribers", "bridge-puts-status",
                   "bridge-sees-status-subscribers", "bridge-sends-clock-query",
                   "bridge-gets-clock-reply"],
         "subjects": ["bridge"]}]
    for vid, _ in accounts.vehicles:
        rules.append({"id": f"vehicle-{vid}-puts-own", "permission": "allow",
                      "flows": ["ingress"], "messages": ["put"],
                      "key_exprs": [vehicle_key(vid, vehicle_prefix)]})
        subjects.append({"id": f"vehicle-{vid}", "usernames": [vid]})
        policies.append({"rules": ["vehicle-subscribes-poses", "vehicle-receives-poses",
                                   f"vehicle-{vid}-puts-own", "vehicle-subscribes-status",
                                   "vehicle-receives-status", "vehicle-serves-clock",
                                   "vehicle-gets-clock-query"],
                         "subjects": [f"vehicle-{vid}"]})
    return {"enabled": True, "default_permission": "deny", "rules": rules,
            "subjects": subjects, "policies": policies}


def router_config(accounts: RouterAccounts, *, listen: tuple[str, ...], dictionary_file: str,
                  keys: KeyConfig | None = None,
                  vehicle_prefix: str = "aaal/vehicle") -> dict[str, object]:
    """A whole router config (JSON-compatible): explicit listeners, no scouting, usrpwd, ACL."""
    if not listen:
        raise ValueError("the router needs at least one listen endpoint")
    for ep in listen:
        if "0.0.0.0" in ep or "[::]" in ep:
            raise ValueError(f"listen endpoint {ep!r}: bind the arena interface, not all")
    return {
        "mode": "router",
        "listen": {"endpoints": list(listen)},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
        "transport": {"auth": {"usrpwd": {"dictionary_file": dictionary_file}}},
        "access_control": access_control(accounts, keys, vehicle_prefix),
    }


def dumps(cfg: dict[str, object]) -> str:
    """JSON text of a config (JSON is valid JSON5, which ``zenohd -c`` reads)."""
    return json.dumps(cfg, indent=2) + "\n"
