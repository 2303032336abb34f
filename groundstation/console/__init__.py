"""The operator's browser console (``groundstation console``): a viser app that is a client of
the station. ``model`` holds the state, ``actions`` the operator's verbs on the blocking client,
``scene`` and ``panels`` the view, ``app`` the process (update loop, one panel per browser).

Who may do what. Several browsers may be connected; at most one holds control (the first to
connect, or whoever presses "Take control"; the others observe, read-only).

- **LAND ALL** (the floating Team window's button and the ``L`` hotkey) works from **every**
  browser, in control or observing, and when nobody holds control: landing the team where it is
  is the safe action, and a safety action must never wait for a browser to take control first.
- Everything else that changes the flight is for the browser in control only: upload,
  preflight, start, pause, resume, reset; **abort** and **emergency stop**, each of them a
  request and a confirmation within 10 s by the same browser; **apply** of a formation and the
  leader's **goto** (and the edits, gizmo drags, jogs and number inputs that preview them).
  Observers' buttons are disabled, and every action checks control again server-side
  (:meth:`~groundstation.console.actions.ConsoleActions._allowed`), so a stale page or a forged
  message gets a "Read-only" notice and nothing is sent. The confirmation is checked again too:
  control moving to another browser drops the open edits and any half-confirmed abort or
  emergency stop, so the old controller's open "MOTORS OFF" dialog sends nothing.
"""
