"""Where the project's shared files (urdf/, config/) are: installed share, or the source tree."""
import os

__all__ = ['resource_path', 'repo_root']


def repo_root():
    """The source checkout's root when running from it, else None."""
    here = os.path.realpath(os.path.dirname(__file__))
    root = os.path.dirname(os.path.dirname(os.path.dirname(here)))
    return root if os.path.isfile(os.path.join(root, 'urdf', 'pneubot.urdf')) else None


def resource_path(*parts):
    """Path of a file under urdf/ or config/ (e.g. resource_path('config', 'sim.yaml')).

    Looks in the installed share directory of pneubot_description (ament
    index) first, then in the source tree, so scripts work from a checkout.
    """
    try:
        from ament_index_python.packages import get_package_share_directory
        share = get_package_share_directory('pneubot_description')
        path = os.path.join(share, *parts)
        if os.path.exists(path):
            return path
    except (ImportError, LookupError, ValueError, OSError):
        pass
    root = repo_root()
    if root is not None:
        return os.path.join(root, *parts)
    raise FileNotFoundError(f'{os.path.join(*parts)}: not installed and no source tree found; '
                            'run ./pneubot setup')
