"""What people and scripts meet: the sidebar panel, menus, the viewport overlay and
legend, file handlers and the command line."""
