"""The operator's browser console (``groundstation console``): a viser app that is a client of
the station. ``model`` holds the state, ``actions`` the operator's verbs on the blocking client,
``scene`` and ``panels`` the view, ``app`` the process (update loop, one panel per browser)."""
