"""Locate the installed configuration files (share/<package>/config) through the ament index."""

from pathlib import Path

from ament_index_python.packages import get_package_share_directory, PackageNotFoundError


def config_path(name: str, package: str = 'headneck_plant') -> Path:
    """Return the installed path of config file ``name`` of ``package``.

    Raises:
        FileNotFoundError: the package is not on AMENT_PREFIX_PATH (source the workspace's
            install/setup.sh) or the file is not installed.
    """
    try:
        share = Path(get_package_share_directory(package))
    except PackageNotFoundError as exc:
        raise FileNotFoundError(
            f'package {package!r} is not on AMENT_PREFIX_PATH; build the workspace and '
            'source install/setup.sh') from exc
    path = share / 'config' / name
    if not path.is_file():
        raise FileNotFoundError(f'{path}: not installed (is it listed in setup.py data_files?)')
    return path
