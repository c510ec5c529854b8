from pcckit.cli import run

run()
