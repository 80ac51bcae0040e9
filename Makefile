# The two set-up commands of the README. Both make .venv and install the project with its test extras,
# at the versions constraints.txt pins (the image installs the same).
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

CHROMIUM := /usr/bin/chromium
SUDO := $(if $(filter 0,$(shell id -u)),,sudo)
# pytest-xdist workers for `make test` (each takes a whole test file; 0: the suite in one process)
TEST_WORKERS ?= 2

.PHONY: run test bench clean

$(STAMP): pyproject.toml constraints.txt
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -c constraints.txt -e '.[test]'
	touch $(STAMP)

run: $(STAMP)
	rm -rf runs/default
	$(BIN)/flexmlfd run beacon_homing --robots 3 --seed 1 --out runs/default

# the GUI tests drive Debian's chromium through Playwright (no browser download)
$(CHROMIUM):
	$(SUDO) apt-get update -qq
	DEBIAN_FRONTEND=noninteractive $(SUDO) apt-get install -y -qq chromium

# the compose tests run each service on its own network namespace (`ip netns`, veth, a bridge; as root)
/bin/ip:
	$(SUDO) apt-get update -qq
	DEBIAN_FRONTEND=noninteractive $(SUDO) apt-get install -y -qq iproute2

# the TLS credentials (`flexmlfd credentials --tls`, tested in the netns tests) are made with openssl
/usr/bin/openssl:
	$(SUDO) apt-get update -qq
	DEBIAN_FRONTEND=noninteractive $(SUDO) apt-get install -y -qq openssl

test: $(STAMP) $(CHROMIUM) /bin/ip /usr/bin/openssl
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/python -m pytest -q -n $(TEST_WORKERS) --dist loadfile

# make bench BENCH_ARGS=--quick: the short version
bench: $(STAMP)
	$(BIN)/python benchmarks/bench.py $(BENCH_ARGS)

clean:
	rm -rf $(VENV) runs .pytest_cache
