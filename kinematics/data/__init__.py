"""Package data: the default geometry (``default.toml``)."""

__all__: list[str] = []
