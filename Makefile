# Quick start:  make run   (set up, reproduce the chapter's FIVE-BAR verification)
#               make test  (set up, run the whole test suite)
.PHONY: setup run test clean

setup:
	@scripts/setup.sh

run: setup
	.venv/bin/scdd reproduce five_bar --out out/five_bar

test: setup
	.venv/bin/python -m pytest -q pytests

clean:
	rm -rf build out
