from fertility_usd.cli import entry

entry()
