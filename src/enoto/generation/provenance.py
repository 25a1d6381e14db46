"""What a generated dataset records of the software that made it (its ``metadata/versions``)."""

from importlib import metadata as importlib_metadata


def versions() -> dict[str, str]:
    """Versions of the packages a dataset's content depends on (its ``metadata/versions``)."""
    out = {}
    for pkg in ("enoto", "gymnasium", "gymnasium-robotics", "mujoco", "jax", "flax", "numpy"):
        try:
            out[pkg] = importlib_metadata.version(pkg)
        except importlib_metadata.PackageNotFoundError:
            out[pkg] = "unknown"
    return out
