"""etswarm.protocol.wire: every byte and key that crosses the network of a swarm run.

The one folder the author of a second client reads (``docs/swarm.md``, "The wire"):

* :mod:`.keys` — every Zenoh key expression, built by one function;
* :mod:`.messages` — the messages: named, versioned types with pure encode/decode;
* :mod:`.chunks` — the chunk header of a payload sent as several replies;
* :mod:`.status` — the status record of an agent's queryable;
* :mod:`.control` — control messages signed for their run (HMAC), the control key record;
* :mod:`.inbound` — the inbound filter every received payload passes; :mod:`.rejects` — why
  a payload was refused, counted by reason;
* :mod:`.idranges` — agent ids as ranges (``"1-25,40"``), in keys and on command lines;
* :mod:`.acl` — the identities of a secured run and their access-control rules.
"""
