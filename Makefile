# The two README commands. Both create .venv/ (pinned PyPI packages, ROS 2 Jazzy wheels) if missing.
PYTHON ?= python3
VENV := .venv
STAMP := $(VENV)/.installed
# The real Jazzy ros2cli / launch / launch_ros (not on PyPI) in a second virtualenv, for the Jazzy tests
# (test_jazzy_install.py, test_ros2_launch.py): `make jazzy` builds it from $(JAZZY_TOOLS) (.ci/run does when
# that exists); `make test` then runs those tests against its ros2 ($$VSC_ROS_JAZZY_ROS2), else they skip.
JAZZY_VENV := .venv-jazzy
JAZZY_STAMP := $(JAZZY_VENV)/.installed
JAZZY_TOOLS ?= ../shared/jazzy-tools
# what `make test` runs (CI: all of test/)
TESTS ?= test

.PHONY: setup run test bench clean jazzy

$(STAMP): requirements.txt setup.py setup.cfg package.xml
	test -x $(VENV)/bin/python || $(PYTHON) -m venv $(VENV)
	$(VENV)/bin/pip install --quiet --upgrade pip
	$(VENV)/bin/pip install --quiet -r requirements.txt
	$(VENV)/bin/pip install --quiet --no-deps -e .
	touch $(STAMP)

setup: $(STAMP)

$(JAZZY_STAMP): requirements.txt setup.py setup.cfg package.xml
	test -x $(JAZZY_TOOLS)/install.sh || { echo "make jazzy: no $(JAZZY_TOOLS)/install.sh (set JAZZY_TOOLS)" >&2; exit 2; }
	test -x $(JAZZY_VENV)/bin/python || $(PYTHON) -m venv $(JAZZY_VENV)
	$(JAZZY_VENV)/bin/pip install --quiet --upgrade pip
	$(JAZZY_VENV)/bin/pip install --quiet -r requirements.txt
	$(JAZZY_VENV)/bin/pip install --quiet --no-deps -e .
	$(JAZZY_TOOLS)/install.sh $(abspath $(JAZZY_VENV))
	touch $(JAZZY_STAMP)

jazzy: $(JAZZY_STAMP)

# Main job on shipped defaults: the paper-000 scenario (TVSC, two-link arm) through ROS 2, recorded
# to MCAP under runs/, analysed into the paper figures.
run: $(STAMP)
	$(VENV)/bin/vsc-ros run tvsc_two_link

test: $(STAMP)
	ros2="$${VSC_ROS_JAZZY_ROS2:-}"; \
	if [ -z "$$ros2" ] && [ -x $(JAZZY_VENV)/bin/ros2 ]; then ros2="$(abspath $(JAZZY_VENV))/bin/ros2"; fi; \
	VSC_ROS_JAZZY_ROS2="$$ros2" $(VENV)/bin/python -m pytest $(TESTS) -q -rs   # -rs: every skipped test with its reason

bench: $(STAMP)
	$(VENV)/bin/vsc-ros bench controllers

clean:
	rm -rf $(VENV) $(JAZZY_VENV) build install log runs
