"""etswarm.protocol.theory: the paper's results as functions, each checked against brute force.

* :mod:`.sampling` — Theorem 1 (which ``h`` are pathological, and why), Corollaries 1-3;
* :mod:`.gains` — the spectral radius of ``F(mu)``, the optimal gain, Properties 1 and 2;
* :mod:`.sweep` — the feasible set of ``h`` over a range, exact boundaries and their causes;
* :mod:`.scaling` — a diagonal ``D`` that makes ``DH``'s spectrum real and simple (Corollary 3);
* :mod:`.transient` — the constant ``beta`` of ``||F^k|| <= beta gamma^k`` (Section IV);
* :mod:`.bounds` — Theorems 3 and 4 and Corollary 4: inter-event bounds and their check;
* :mod:`.brute_force` — ``F(mu)`` built with ``expm``: the ground truth of the tests.
"""
