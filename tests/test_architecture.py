"""Rules of the layout that no linter checks for us."""

from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PRODUCT_PACKAGES = ("cowalk", "cowalk_cli", "device_bridge", "server")


def test_product_code_never_reads_the_shared_folder_at_run_time() -> None:
    offenders = [
        str(path.relative_to(ROOT))
        for package in PRODUCT_PACKAGES
        for path in (ROOT / package).rglob("*.py")
        if "../shared" in path.read_text("utf-8") or "/shared/data" in path.read_text("utf-8")
    ]
    assert offenders == []


def test_domain_package_does_no_printing_or_file_writing() -> None:
    offenders = [
        str(path.relative_to(ROOT))
        for path in (ROOT / "cowalk").rglob("*.py")
        if any(word in path.read_text("utf-8") for word in ("print(", "open(", ".write_text(", "savefig("))
    ]
    assert offenders == []
