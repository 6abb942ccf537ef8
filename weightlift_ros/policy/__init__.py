"""The policy layer (paper §3): the motor program of PD controllers (Eq. 1), the imitation
policy that times it, and the coupling measure C (Eq. 2-3)."""
