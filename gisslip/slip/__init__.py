"""Slip models: mixture of experts gated on thermal inertia (see issue 4)."""
