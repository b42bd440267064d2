"""Device drivers: one folder per device family, each speaking its real byte protocol."""
