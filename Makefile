# Quick start:  make run   (set up, reproduce the chapter's FIVE-BAR verification, then a short real-time loop)
#               make test  (set up, run the whole test suite)
.PHONY: setup run test bench fuzz-long longrun soak clean

setup:
	@scripts/setup.sh

# the loop's demonstration with --miss-budget 1: the host's missed periods are reported, not fatal
# (a busy machine misses more than the default 0.1%); a lost state or command still fails it
run: setup
	.venv/bin/scdd reproduce five_bar --out out/five_bar
	.venv/bin/scdd hil five_bar --duration 3 --out out/hil --force --miss-budget 1

test: setup
	.venv/bin/python -m pytest -q -n 2 --dist loadfile pytests

# separate long commands (not part of the test command)
bench: setup
	.venv/bin/scdd bench --json out/benchmarks.json

fuzz-long: setup
	.venv/bin/scdd fuzz --long --out out/fuzz_long.json

longrun: setup
	.venv/bin/scdd longrun --robots five_bar,hexa --steps 10000000 --out out/longrun.json

soak: setup
	.venv/bin/scdd hil five_bar --duration 600 --out out/soak --force

clean:
	rm -rf build out
