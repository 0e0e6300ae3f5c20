"""Math and physics: the signal model (eqs 5-7), frames (eqs 1-4), the gradient law
(eqs 10-17), obstacles, and the rule of a true link. No SimPy, no processes."""
