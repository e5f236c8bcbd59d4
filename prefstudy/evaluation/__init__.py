"""Evaluation (notebooks 06-08): metrics, scoring on the test split, Table I and the paper's
claims, figures, active queries and the closed loop."""
