"""omnisim: a pymunk simulation of a holonomic base that stands in for motors and encoders."""

__all__: list[str] = []
