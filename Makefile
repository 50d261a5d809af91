# Two commands do everything (see README.md):
#   make reproduce   every figure and number of the paper into results/
#   make test        the whole test suite, notebooks included (nbval, strict)
# Both create .venv on first use and reuse it afterwards; it is refreshed when pyproject.toml changes.

PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV   := .venv
PY     := $(VENV)/bin/python
OUT    ?= results
CHROMIUM ?= /usr/bin/chromium

.PHONY: reproduce test portability browser sandbox docker-sandbox lab bench student grade-bench clean-venv book book-instructor test-book
.PRECIOUS: $(VENV)/.installed-%

# One stamp per set of extras: each target installs what it needs (the core for reproduce,
# the notebooks extra for lab, everything for test), and reinstalls when pyproject.toml changes.
$(VENV)/.installed-%: pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e ".$(if $(filter core,$*),,[$*])"
	touch $@

reproduce: $(VENV)/.installed-core
	$(PY) -m cbf_lab reproduce --out $(OUT)/

test: $(VENV)/.installed-test browser sandbox
	MPLBACKEND=Agg CBF_LAB_CHROMIUM=$(CHROMIUM) $(PY) -m pytest -W error --nbval --nbval-current-env \
		--nbval-sanitize-with tests/nbval_sanitize.cfg tests notebooks

# By hand, not in CI (about half an hour): strict nbval and the tests that compare numbers under every
# OpenBLAS kernel this CPU can run and with numpy's SIMD loops off (CONVENTIONS.md, "Numbers across machines").
portability: $(VENV)/.installed-test
	$(PY) tools/portability.py

# Chromium for tests/test_browser_panels.py (the playwright package of the test extra drives it; no browser
# download from anywhere). Installed with apt-get when $(CHROMIUM) is missing, as root or through
# passwordless sudo. Where that is impossible this says so and the browser test skips with the same hint
# (.ci/run sets CBF_LAB_REQUIRE_BROWSER=1, which turns that skip into a failure).
browser:
	@if [ -x $(CHROMIUM) ]; then exit 0; fi; \
	sudo=""; [ "$$(id -u)" = 0 ] || sudo="sudo -n"; \
	if command -v apt-get >/dev/null && { [ -z "$$sudo" ] || sudo -n true 2>/dev/null; }; then \
		echo "make browser: installing Chromium: apt-get install -y chromium"; \
		$$sudo env DEBIAN_FRONTEND=noninteractive sh -c 'apt-get update -qq && apt-get install -y -qq chromium' \
			|| echo "make browser: apt-get could not install chromium"; \
	fi; \
	[ -x $(CHROMIUM) ] || echo "make browser: no $(CHROMIUM), the browser test will be skipped;" \
		"install Chromium with: apt-get install -y chromium (as root)"

# bubblewrap for the course's grader (tests/test_course_grading.py): each submission's kernel runs in a bwrap
# sandbox (no network, only the package and its own folder). Installed with apt-get like Chromium above; where
# that is impossible the grader falls back to unshare or a plain subprocess and says what that does not prevent.
sandbox:
	@if command -v bwrap >/dev/null; then exit 0; fi; \
	sudo=""; [ "$$(id -u)" = 0 ] || sudo="sudo -n"; \
	if command -v apt-get >/dev/null && { [ -z "$$sudo" ] || sudo -n true 2>/dev/null; }; then \
		echo "make sandbox: installing bubblewrap: apt-get install -y bubblewrap"; \
		$$sudo env DEBIAN_FRONTEND=noninteractive sh -c 'apt-get update -qq && apt-get install -y -qq bubblewrap' \
			|| echo "make sandbox: apt-get could not install bubblewrap"; \
	fi; \
	command -v bwrap >/dev/null || echo "make sandbox: no bwrap, the grader uses unshare or a plain subprocess;" \
		"install it with: apt-get install -y bubblewrap (as root)"

# The grader's strongest level, a Docker container per submission: installs docker.io and starts a daemon
# when none answers (as root or through passwordless sudo). Not part of `make test` (it starts a system
# daemon); .ci/run calls it, so CI grades in containers where its machine can run them, and the grader
# falls back to bwrap wherever they cannot.
docker-sandbox:
	@if docker info >/dev/null 2>&1; then exit 0; fi; \
	sudo=""; [ "$$(id -u)" = 0 ] || sudo="sudo -n"; \
	if [ -n "$$sudo" ] && ! sudo -n true 2>/dev/null; then \
		echo "make docker-sandbox: needs root or passwordless sudo; the grader uses bwrap"; exit 0; fi; \
	if ! command -v dockerd >/dev/null && command -v apt-get >/dev/null; then \
		echo "make docker-sandbox: installing Docker: apt-get install -y docker.io"; \
		$$sudo env DEBIAN_FRONTEND=noninteractive sh -c 'apt-get update -qq && apt-get install -y -qq docker.io' \
			|| echo "make docker-sandbox: apt-get could not install docker.io"; \
	fi; \
	if command -v dockerd >/dev/null; then \
		echo "make docker-sandbox: starting dockerd (log: $${TMPDIR:-/tmp}/cbf-lab-dockerd.log)"; \
		$$sudo sh -c "nohup dockerd > $${TMPDIR:-/tmp}/cbf-lab-dockerd.log 2>&1 &"; \
		for i in $$(seq 30); do docker info >/dev/null 2>&1 && break; sleep 1; done; \
	fi; \
	docker info >/dev/null 2>&1 && echo "make docker-sandbox: a Docker daemon answers" \
		|| echo "make docker-sandbox: no Docker daemon; the grader uses bwrap, unshare or a plain subprocess"

# By hand: 60 copies of notebook 02 graded with --jobs 2 (the issue's target: 10 minutes on 2 cores)
grade-bench: $(VENV)/.installed-test sandbox
	MPLBACKEND=Agg $(PY) benchmarks/grade_class.py --copies 60 --jobs 2

# --allow-root only when run as root (containers, CI boxes); --no-browser: open the printed URL yourself.
lab: $(VENV)/.installed-notebooks
	$(VENV)/bin/jupyter lab --notebook-dir=notebooks --no-browser $(if $(filter 0,$(shell id -u)),--allow-root)

student: $(VENV)/.installed-course
	$(PY) -m cbf_lab course student --out $(or $(STUDENT),student)/

bench: $(VENV)/.installed-test
	$(PY) benchmarks/controller.py

# The course site from the notebooks as committed (nothing executed). make book: the student
# edition (no solution, no instructor guide) -> book/_build/html/index.html; make book-instructor:
# the notebooks with their solutions and the guide -> book/_build/instructor/html/index.html
book: $(VENV)/.installed-book
	$(PY) book/build.py

book-instructor: $(VENV)/.installed-book
	$(PY) book/build.py --instructor

# The site in headless Chromium (needs apt-get install chromium), and a fresh venv from binder/
test-book: book $(VENV)/.installed-test
	CBF_LAB_TEST_BOOK=1 MPLBACKEND=Agg $(PY) -m pytest -W error -q tests/test_book.py

clean-venv:
	rm -rf $(VENV)
