"""Which GPUs this machine has, asked of the drivers themselves (ctypes, no Taichi).

`python -m app.gpu_probe` prints {"cuda": [names], "vulkan": [[name, kind], ...]} as JSON,
kind being Vulkan's device type: discrete, integrated, virtual, cpu (a software renderer
such as Mesa's lavapipe/llvmpipe or SwiftShader) or other. app.backend runs it in a
subprocess, so that a driver that crashes while probed cannot take the program with it.
"""
import ctypes
import json
import sys

VULKAN_KINDS = ("other", "integrated", "discrete", "virtual", "cpu")
"""VkPhysicalDeviceType, by value."""


def cuda_devices() -> list[str]:
    """Names of the CUDA devices the driver reports (none without libcuda or a device)."""
    try:
        cuda = ctypes.CDLL("libcuda.so.1")
    except OSError:
        return []
    count = ctypes.c_int(0)
    if cuda.cuInit(0) != 0 or cuda.cuDeviceGetCount(ctypes.byref(count)) != 0:
        return []
    names = []
    for k in range(count.value):
        device, name = ctypes.c_int(0), ctypes.create_string_buffer(256)
        if cuda.cuDeviceGet(ctypes.byref(device), k) == 0 and cuda.cuDeviceGetName(name, 256, device) == 0:
            names.append(name.value.decode(errors="replace"))
    return names


class _AppInfo(ctypes.Structure):
    _fields_ = [("sType", ctypes.c_uint32), ("pNext", ctypes.c_void_p), ("pApplicationName", ctypes.c_char_p),
                ("applicationVersion", ctypes.c_uint32), ("pEngineName", ctypes.c_char_p),
                ("engineVersion", ctypes.c_uint32), ("apiVersion", ctypes.c_uint32)]


class _InstanceInfo(ctypes.Structure):
    _fields_ = [("sType", ctypes.c_uint32), ("pNext", ctypes.c_void_p), ("flags", ctypes.c_uint32),
                ("pApplicationInfo", ctypes.POINTER(_AppInfo)), ("enabledLayerCount", ctypes.c_uint32),
                ("ppEnabledLayerNames", ctypes.c_void_p), ("enabledExtensionCount", ctypes.c_uint32),
                ("ppEnabledExtensionNames", ctypes.c_void_p)]


def vulkan_devices() -> list[tuple[str, str]]:
    """(name, kind) of each Vulkan physical device (none without the loader or a driver)."""
    try:
        vk = ctypes.CDLL("libvulkan.so.1")
    except OSError:
        return []
    app = _AppInfo(sType=0, pApplicationName=b"gpu_probe", apiVersion=1 << 22)   # Vulkan 1.0
    info = _InstanceInfo(sType=1, pApplicationInfo=ctypes.pointer(app))
    instance = ctypes.c_void_p()
    if vk.vkCreateInstance(ctypes.byref(info), None, ctypes.byref(instance)) != 0:
        return []
    vk.vkDestroyInstance.argtypes = [ctypes.c_void_p, ctypes.c_void_p]
    vk.vkEnumeratePhysicalDevices.argtypes = [ctypes.c_void_p, ctypes.POINTER(ctypes.c_uint32), ctypes.c_void_p]
    vk.vkGetPhysicalDeviceProperties.argtypes = [ctypes.c_void_p, ctypes.c_void_p]
    try:
        count = ctypes.c_uint32(0)
        if vk.vkEnumeratePhysicalDevices(instance, ctypes.byref(count), None) != 0 or not count.value:
            return []
        handles = (ctypes.c_void_p * count.value)()
        if vk.vkEnumeratePhysicalDevices(instance, ctypes.byref(count), handles) not in (0, 5):  # 5: incomplete
            return []
        devices = []
        for handle in handles[:count.value]:
            # VkPhysicalDeviceProperties: four uint32 (versions and ids), deviceType, then
            # deviceName[256]; the limits behind them are not read (the buffer is ample)
            props = ctypes.create_string_buffer(4096)
            vk.vkGetPhysicalDeviceProperties(handle, props)
            kind = int.from_bytes(props.raw[16:20], "little")
            name = props.raw[20:276].split(b"\0", 1)[0].decode(errors="replace")
            devices.append((name, VULKAN_KINDS[kind] if kind < len(VULKAN_KINDS) else "other"))
        return devices
    finally:
        vk.vkDestroyInstance(instance, None)


if __name__ == "__main__":
    json.dump({"cuda": cuda_devices(), "vulkan": vulkan_devices()}, sys.stdout)
