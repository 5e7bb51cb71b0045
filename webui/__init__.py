"""The SafeLand ground-station page (viser). Imports the core; the core never imports this."""
