"""What the add-on keeps between calls: scene settings, the undo states of what it
shows, and the last operator's result."""
