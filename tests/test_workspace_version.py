"""Every package under src/ carries the one workspace version, in package.xml and setup.cfg
alike, and CHANGELOG.md has an entry for the versions before it."""

import configparser
import json
from pathlib import Path
import re
import xml.etree.ElementTree as ET

import pytest

pytestmark = pytest.mark.unit

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = sorted(p.parent for p in (ROOT / 'src').glob('*/package.xml'))


def _versions():
    found = {}
    for pkg in PACKAGES:
        found[f'{pkg.name}/package.xml'] = ET.parse(pkg / 'package.xml').findtext('version')
        cfg = configparser.ConfigParser(interpolation=None)
        cfg.read(pkg / 'setup.cfg')
        found[f'{pkg.name}/setup.cfg'] = cfg.get('metadata', 'version')
    return found


def test_one_workspace_version():
    found = _versions()
    listed = json.loads((ROOT / 'colcon.meta').read_text())['names']
    assert {p.name for p in PACKAGES} == set(listed), listed     # every package, built
    assert len(set(found.values())) == 1, found


def test_changelog_lists_earlier_versions():
    version = next(iter(_versions().values()))
    text = (ROOT / 'CHANGELOG.md').read_text()
    assert '## [Unreleased]' in text
    released = re.findall(r'^## \[(\d+\.\d+\.\d+)\] - \d{4}-\d{2}-\d{2}$', text, re.MULTILINE)
    assert released and all(tuple(map(int, v.split('.'))) < tuple(map(int, version.split('.')))
                            for v in released), (version, released)
