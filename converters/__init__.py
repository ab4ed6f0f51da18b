from calibkit.cli_support import toolkit_version as _toolkit_version

__version__ = _toolkit_version()
