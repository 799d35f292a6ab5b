"""Listing connected devices, with every source faked."""

import dataclasses
from types import SimpleNamespace

import pytest

from drivers.discovery import (
    DeviceInfo,
    board_name,
    displays,
    list_devices,
    oak_devices,
    serial_ports,
    v4l2_cameras,
)


def test_v4l2_nodes_named_from_sysfs(tmp_path):
    dev, sysfs = tmp_path / "dev", tmp_path / "sys"
    dev.mkdir()
    for n in (0, 1, 10, 2):
        (dev / f"video{n}").touch()
    (dev / "videoX").touch()                                  # not a numbered node
    for n, name, index in ((0, "HD Pro Webcam C920", "0"), (1, "HD Pro Webcam C920", "1")):
        (sysfs / f"video{n}").mkdir(parents=True)
        (sysfs / f"video{n}" / "name").write_text(name + "\n")
        (sysfs / f"video{n}" / "index").write_text(index + "\n")
    found = v4l2_cameras(dev=dev, sysfs=sysfs)
    assert [d.id for d in found] == [str(dev / f"video{n}") for n in (0, 1, 2, 10)]
    assert found[0] == DeviceInfo("camera", "uvc", str(dev / "video0"), "HD Pro Webcam C920")
    assert "node index 1" in found[1].description
    assert found[2].description == "V4L2 device"              # no sysfs entry


def test_oak_devices_from_depthai():
    info = SimpleNamespace(getDeviceId=lambda: "14442C10D13EABCE00", name="1.2", state="XLinkDeviceState.X_LINK_UNBOOTED")
    dai = SimpleNamespace(Device=SimpleNamespace(getAllAvailableDevices=lambda: [info]))
    (d,) = oak_devices(dai=dai)
    assert (d.kind, d.backend, d.id) == ("depth camera", "oak", "14442C10D13EABCE00")
    assert "unbooted" in d.description


def port(device, vid=None, pid=None, description="n/a"):
    return SimpleNamespace(device=device, vid=vid, pid=pid, description=description)


def test_serial_ports_mark_scanner_boards():
    ports = [port("/dev/ttyUSB0", 0x1A86, 0x7523, "USB Serial"), port("/dev/ttyACM0", 0x2341, 0x0043, "Arduino Uno"),
             port("/dev/ttyS0"), port("/dev/ttyUSB1", 0x067B, 0x2303, "PL2303")]
    found = {d.id: d.description for d in serial_ports(comports=lambda: ports)}
    assert "/dev/ttyS0" not in found                          # legacy port, nothing attached
    assert found["/dev/ttyUSB0"] == "USB Serial, USB 1A86:7523, likely scanner controller: CH340 USB-serial (Arduino clone)"
    assert "likely scanner controller: Arduino" in found["/dev/ttyACM0"]
    assert found["/dev/ttyUSB1"] == "PL2303, USB 067B:2303"
    assert board_name(0x0403, 0x6015).startswith("FTDI FT231X")
    assert board_name(0x067B, 0x2303) is None and board_name(None, None) is None


def test_displays_from_sizes_or_environment():
    found = displays(sizes=lambda: [(1920, 1080), (1280, 800)])
    assert [(d.id, d.description) for d in found] == [("0", "1920x1080"), ("1", "1280x800")]


def test_displays_from_environment_without_pygame(monkeypatch):
    import sys
    monkeypatch.setitem(sys.modules, "pygame", None)
    monkeypatch.setenv("DISPLAY", ":1")
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.delenv("SDL_VIDEODRIVER", raising=False)
    found = displays(environ={"DISPLAY": ":1"})
    assert [d.id for d in found] == [":1"] and "install the projector extra" in found[0].description


def test_a_failing_source_is_skipped_and_logged(caplog):
    def broken():
        raise RuntimeError("libusb exploded")

    cam = DeviceInfo("camera", "uvc", "/dev/video0", "cam")
    found = list_devices(sources=[lambda: [cam], broken, list])
    assert found == [cam]
    assert "libusb exploded" in caplog.text


def test_device_info_is_frozen():
    d = DeviceInfo("camera", "uvc", "0", "x")
    with pytest.raises(dataclasses.FrozenInstanceError):
        d.id = "1"
