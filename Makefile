# Quick start:  make run   (set up, reproduce the chapter's FIVE-BAR verification, then a short real-time loop)
#               make test  (set up, run the whole test suite)
.PHONY: setup run test clean

setup:
	@scripts/setup.sh

run: setup
	.venv/bin/scdd reproduce five_bar --out out/five_bar
	.venv/bin/scdd hil five_bar --duration 3 --out out/hil

test: setup
	.venv/bin/python -m pytest -q pytests

clean:
	rm -rf build out
