"""etswarm.agents — one asyncio process per agent over Eclipse Zenoh (imports ``protocol`` only).

``python -m agents SCENARIO --id I`` (or ``etswarm agent``) runs one agent: the leader (0) or a
follower (1..N) wrapping :class:`protocol.observer.FollowerObserver`. The pieces: the one Zenoh
config builder (:mod:`.zenoh_config`), clocks (:mod:`.clock`: timerfd, virtual time), the step
loops over an injected clock and transport (:mod:`.agent`, :mod:`.memory` for tests), plans
(:mod:`.plan`), traces (:mod:`.trace`) and the process lifecycle (:mod:`.process`). See
``docs/swarm.md``.
"""
