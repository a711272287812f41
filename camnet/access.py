"""zenoh access control generated from the lab: who may say what, on which keys (default deny).

Every camnet process loads the same rules (from the keys folder's `lab.json`), so whichever peer
receives a message checks it against the sender's certificate common name:

- camera `c` may put/delete measurements and node info, declare its queryables, answer queries
  and declare its liveliness token, on `camnet/<room>/node/c/**` and `camnet/<room>/alive/c` only;
- the head may subscribe, query (nodes, their clocks, liveliness), put the room's estimate (and
  the occluder priors it forwards) and hold its own liveliness token (`camnet/<room>/head/*`);
- an observer may only subscribe and query.

zenoh checks a message against the rules of the *remote* end's subject, in the direction it
travels, so the rules also allow what flows *to* each role (the head's subscriptions and queries
towards the cameras; the answers, and an observer's subscriptions, towards the head and the
observers — what they may not send is refused where it arrives): in peer mode a subscriber's
`declare_subscriber` leaves on egress and must be allowed there, or no publication ever comes back.
A subscriber's key expression must lie inside a rule's keys, hence `camnet/<room>/**`.
"""

from __future__ import annotations

from typing import Any

from camnet.keys import HEAD, Lab
from camnet.protocol import estimate_key, head_wildcard, liveliness_key, node_keys, occluders_key, room_keys

READS = ["declare_subscriber", "query", "declare_liveliness_subscriber", "liveliness_query"]
ANSWERS = ["put", "delete", "reply", "liveliness_token", "declare_queryable"]


def _rule(rule_id: str, flow: str, messages: list[str], keys: list[str]) -> dict[str, Any]:
    return {"id": rule_id, "permission": "allow", "flows": [flow], "messages": messages, "key_exprs": keys}


def access_control(lab: Lab) -> dict[str, Any]:
    """The `access_control` section of a zenoh config for `lab` (see the module docstring)."""
    everything = [room_keys(lab.room)]
    rules = [_rule("head-sends", "ingress", READS, everything),
             _rule("head-publishes", "ingress", ["put"], [estimate_key(lab.room), occluders_key(lab.room)]),
             _rule("head-alive", "ingress", ["liveliness_token"], [head_wildcard(lab.room)]),
             _rule("observer-sends", "ingress", READS, everything),
             _rule("to-readers", "egress", ANSWERS + READS, everything),
             _rule("to-cameras", "egress", READS, everything)]
    subjects = [{"id": HEAD, "cert_common_names": [HEAD]}]
    policies = [{"rules": ["head-sends", "head-publishes", "head-alive", "to-readers"], "subjects": [HEAD]}]
    for camera in lab.cameras:
        rules.append(_rule(f"camera-{camera}-sends", "ingress", ANSWERS,
                           [node_keys(lab.room, camera), liveliness_key(lab.room, camera)]))
        subjects.append({"id": f"camera-{camera}", "cert_common_names": [camera]})
        policies.append({"rules": [f"camera-{camera}-sends", "to-cameras"], "subjects": [f"camera-{camera}"]})
    for observer in lab.observers:
        subjects.append({"id": f"observer-{observer}", "cert_common_names": [observer]})
        policies.append({"rules": ["observer-sends", "to-readers"], "subjects": [f"observer-{observer}"]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects,
            "policies": policies}
