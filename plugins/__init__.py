"""Built-in stage plugins (installed as ``grasp_daemon_plugins``), one stage per module."""
