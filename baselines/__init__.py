"""Competitor methods written on the arm2air_opt framework, judged by the same verifier."""

__all__: list[str] = []
