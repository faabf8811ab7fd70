//! Instance, device selection, queue, allocator: the `Context` every GPU object hangs off.

use super::vk_call;
use crate::error::{Error, Result};
use ash::vk;
use gpu_allocator::vulkan::{Allocator, AllocatorCreateDesc};
use std::ffi::{c_void, CStr};
use std::mem::ManuallyDrop;
use std::sync::atomic::{AtomicU32, Ordering};
use std::sync::{Arc, Mutex};

/// Validation-layer messages of severity ERROR seen by this process (all contexts).
static VALIDATION_ERRORS: AtomicU32 = AtomicU32::new(0);

/// How many validation errors the Khronos layer has reported in this process so far.
/// Always 0 when validation is off (see [`ContextOptions::validation`]).
pub fn validation_error_count() -> u32 {
    VALIDATION_ERRORS.load(Ordering::SeqCst)
}

/// The most bytes a scene array bound as a uniform buffer holds, whatever the device
/// allows: lavapipe's maxUniformBufferRange, and the size of a GPU's constant caches.
pub const MAX_UNIFORM_TABLE_BYTES: u32 = 1 << 16;

const VALIDATION_LAYER: &CStr = c"VK_LAYER_KHRONOS_validation";

const INSTALL_HINT: &str = "install a Vulkan loader and driver; on Debian or Ubuntu without a GPU: \
     `apt-get install libvulkan1 mesa-vulkan-drivers` (Mesa's lavapipe, a CPU Vulkan driver), \
     or run `ci/setup.sh` from the raywave repository";

/// Which device to use.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub enum DeviceChoice {
    /// A discrete GPU first, then integrated, virtual, and CPU (lavapipe) last.
    #[default]
    Best,
    /// The N-th device in `raywave devices` order.
    Index(usize),
    /// The first device whose name contains this text (case-insensitive).
    Name(String),
}

impl std::str::FromStr for DeviceChoice {
    type Err = std::convert::Infallible;
    fn from_str(s: &str) -> std::result::Result<Self, Self::Err> {
        Ok(match s.parse::<usize>() {
            Ok(i) => DeviceChoice::Index(i),
            Err(_) => DeviceChoice::Name(s.to_string()),
        })
    }
}

#[derive(Clone, Debug, Default)]
pub struct ContextOptions {
    pub device: DeviceChoice,
    /// Enable the Khronos validation layer and count its errors. `None` reads the
    /// environment variable `RAYWAVE_VALIDATION` (`1` enables).
    pub validation: Option<bool>,
    /// A smaller limit than the device's maxStorageBufferRange on the bytes of one scene
    /// array's binding: arrays beyond it are split into parts (tests use it to split
    /// small scenes; per-tile queues keep the device's limit).
    pub max_scene_binding_bytes: Option<u32>,
    /// Whether small read-only scene arrays are bound as uniform buffers
    /// (`Context::scene_uniform_bytes`). None: on CPU devices (lavapipe), where a uniform
    /// buffer's load at a per-lane index is a gather and a storage buffer's a loop over the
    /// lanes (docs/benchmarks.md, "Uniform tables and while-while traversal"); tests turn
    /// it off to compare.
    pub uniform_tables: Option<bool>,
    /// SIMD lanes a CPU driver (lavapipe) should compile for in this process, 4 or 8
    /// (None: 4). A request for the process: honoured at its first Vulkan use, and only
    /// where `LP_NATIVE_VECTOR_WIDTH` is unset (`lanes`; `render::cpu_lanes` chooses by
    /// scene).
    pub cpu_lanes: Option<u32>,
}

/// What a device is, as `raywave devices` prints it.
#[derive(Clone, Debug)]
pub struct DeviceInfo {
    pub index: usize,
    pub name: String,
    pub device_type: vk::PhysicalDeviceType,
    pub api_version: u32,
    pub driver: String,
    pub max_storage_buffer_range: u32,
    pub max_per_stage_storage_buffers: u32,
    pub max_uniform_buffer_range: u32,
    pub max_per_stage_uniform_buffers: u32,
    pub max_compute_workgroup_count: [u32; 3],
    pub max_workgroup_threads: u32, // maxComputeWorkGroupInvocations, capped by maxComputeWorkGroupSize[0]
    pub timestamp_period_ns: f32,
    pub shader_float64: bool,
    pub vendor_id: u32,
    pub device_id: u32,
    pub pipeline_cache_uuid: [u8; 16], // which pipeline cache data the driver accepts
    /// Bytes of the largest device-local memory heap (where kernels' buffers live).
    pub device_memory_bytes: u64,
    /// The device has VK_KHR_acceleration_structure, VK_KHR_ray_query and
    /// VK_KHR_deferred_host_operations with the features they need (the `ray-query`
    /// backend): a context on it enables them.
    pub ray_query: bool,
    /// Devices below Vulkan 1.3 or without a compute queue are listed but not usable.
    pub usable: bool,
}

impl DeviceInfo {
    pub fn type_name(&self) -> &'static str {
        match self.device_type {
            vk::PhysicalDeviceType::DISCRETE_GPU => "discrete GPU",
            vk::PhysicalDeviceType::INTEGRATED_GPU => "integrated GPU",
            vk::PhysicalDeviceType::VIRTUAL_GPU => "virtual GPU",
            vk::PhysicalDeviceType::CPU => "CPU",
            _ => "other",
        }
    }

    /// A CPU implementation (lavapipe): its device memory is the host's.
    pub fn is_cpu(&self) -> bool {
        self.device_type == vk::PhysicalDeviceType::CPU
    }

    /// Mesa's lavapipe, whose compiler (llvmpipe) compiles at the first dispatch.
    pub fn is_lavapipe(&self) -> bool {
        self.name.starts_with("llvmpipe")
    }

    pub fn api_version_string(&self) -> String {
        let v = self.api_version;
        format!("{}.{}.{}", vk::api_version_major(v), vk::api_version_minor(v), vk::api_version_patch(v))
    }

    fn rank(&self) -> u32 {
        match self.device_type {
            vk::PhysicalDeviceType::DISCRETE_GPU => 0,
            vk::PhysicalDeviceType::INTEGRATED_GPU => 1,
            vk::PhysicalDeviceType::VIRTUAL_GPU => 2,
            vk::PhysicalDeviceType::CPU => 3,
            _ => 4,
        }
    }
}

pub(super) struct Inner {
    _entry: ash::Entry, // keeps the loader library loaded
    pub instance: ash::Instance,
    debug: Option<(ash::ext::debug_utils::Instance, vk::DebugUtilsMessengerEXT)>,
    pub physical: vk::PhysicalDevice,
    pub device: ash::Device,
    /// VK_KHR_acceleration_structure's functions, where the device has the ray-query backend.
    pub accel: Option<ash::khr::acceleration_structure::Device>,
    pub queue: Mutex<vk::Queue>,
    pub queue_family: u32,
    pub allocator: ManuallyDrop<Mutex<Allocator>>,
    pub info: DeviceInfo,
    pub pipeline_cache: Mutex<Option<super::pipeline_cache::PipelineCacheFile>>, // see Context::use_pipeline_cache
    pub scene_binding_bytes: u32,                                                // see Context::scene_binding_bytes
    pub scene_uniform_bytes: u32,                                                // see Context::scene_uniform_bytes
    /// Whether the queue writes timestamps (its family's timestampValidBits > 0).
    pub timestamps: bool,
    /// Device time per kernel name while `Context::time_kernels` is on (None: off).
    pub kernel_times: Mutex<Option<Vec<KernelTime>>>,
}

/// The device time of one kernel's dispatches, from timestamps around each
/// (`Context::time_kernels`).
#[derive(Clone, Debug, PartialEq)]
pub struct KernelTime {
    pub kernel: String,
    pub time: std::time::Duration,
    pub dispatches: u64,
}

impl Drop for Inner {
    fn drop(&mut self) {
        // SAFETY: every object created from this device holds an Arc<Inner>, so none is
        // alive now; wait for the queue, then destroy in reverse order of creation.
        unsafe {
            let _ = self.device.device_wait_idle();
            self.close_pipeline_cache();
            ManuallyDrop::drop(&mut self.allocator);
            self.device.destroy_device(None);
            if let Some((loader, messenger)) = self.debug.take() {
                loader.destroy_debug_utils_messenger(messenger, None);
            }
            self.instance.destroy_instance(None);
        }
    }
}

/// The Vulkan instance, one device and its compute queue. Cheap to clone.
#[derive(Clone)]
pub struct Context {
    pub(super) inner: Arc<Inner>,
}

unsafe extern "system" fn debug_callback(
    severity: vk::DebugUtilsMessageSeverityFlagsEXT,
    _types: vk::DebugUtilsMessageTypeFlagsEXT,
    data: *const vk::DebugUtilsMessengerCallbackDataEXT<'_>,
    _user: *mut c_void,
) -> vk::Bool32 {
    // SAFETY: the layer passes a valid callback-data pointer whose message is a C string.
    let message = unsafe {
        data.as_ref().and_then(|d| d.message_as_c_str()).map(|m| m.to_string_lossy().into_owned()).unwrap_or_default()
    };
    if severity.contains(vk::DebugUtilsMessageSeverityFlagsEXT::ERROR) {
        VALIDATION_ERRORS.fetch_add(1, Ordering::SeqCst);
        eprintln!("vulkan validation error: {message}");
    } else {
        eprintln!("vulkan validation warning: {message}");
    }
    vk::FALSE
}

fn load_entry(cpu_lanes: Option<u32>) -> Result<ash::Entry> {
    // lavapipe's vector width must be in the environment before the driver loads.
    super::lanes::choose(cpu_lanes);
    // SAFETY: loading the system Vulkan loader; it is not unloaded while the Entry lives.
    unsafe { ash::Entry::load() }.map_err(|e| Error::NoDevice(format!("no Vulkan loader found ({e}): {INSTALL_HINT}")))
}

fn create_instance(entry: &ash::Entry, validation: bool) -> Result<ash::Instance> {
    let app = vk::ApplicationInfo::default()
        .application_name(c"raywave")
        .engine_name(c"raywave")
        .api_version(vk::API_VERSION_1_3);
    let mut layers = Vec::new();
    let mut extensions = Vec::new();
    if validation {
        // SAFETY: plain enumeration call on a loaded entry.
        let available = unsafe { entry.enumerate_instance_layer_properties() }
            .map_err(vk_call("vkEnumerateInstanceLayerProperties"))?;
        let found = available.iter().any(|l| l.layer_name_as_c_str().is_ok_and(|n| n == VALIDATION_LAYER));
        if !found {
            return Err(Error::NoDevice(
                "validation was requested (RAYWAVE_VALIDATION=1) but VK_LAYER_KHRONOS_validation \
                 is not installed: `apt-get install vulkan-validationlayers`"
                    .into(),
            ));
        }
        layers.push(VALIDATION_LAYER.as_ptr());
        extensions.push(ash::ext::debug_utils::NAME.as_ptr());
    }
    let info = vk::InstanceCreateInfo::default()
        .application_info(&app)
        .enabled_layer_names(&layers)
        .enabled_extension_names(&extensions);
    // SAFETY: the create info and the arrays it points to outlive the call.
    // Any failure here is the Vulkan installation's (no driver, a broken driver manifest,
    // which the loader may report as "out of host memory"): say how to install one.
    unsafe { entry.create_instance(&info, None) }
        .map_err(|e| Error::NoDevice(format!("no working Vulkan driver found (vkCreateInstance: {e}): {INSTALL_HINT}")))
}

/// The physical devices of an instance; a failure is the installation's, as above.
fn physical_devices(instance: &ash::Instance) -> Result<Vec<vk::PhysicalDevice>> {
    // SAFETY: plain enumeration on a live instance.
    unsafe { instance.enumerate_physical_devices() }.map_err(|e| {
        Error::NoDevice(format!(
            "the Vulkan loader cannot list devices (vkEnumeratePhysicalDevices: {e}): {INSTALL_HINT}"
        ))
    })
}

fn describe(instance: &ash::Instance, index: usize, pd: vk::PhysicalDevice) -> DeviceInfo {
    // SAFETY: queries on a physical device enumerated from this instance.
    unsafe {
        let mut driver = vk::PhysicalDeviceDriverProperties::default();
        let mut props2 = vk::PhysicalDeviceProperties2::default().push_next(&mut driver);
        instance.get_physical_device_properties2(pd, &mut props2);
        let props = props2.properties;
        let features = instance.get_physical_device_features(pd);
        let has_compute = instance
            .get_physical_device_queue_family_properties(pd)
            .iter()
            .any(|q| q.queue_flags.contains(vk::QueueFlags::COMPUTE));
        let memory = instance.get_physical_device_memory_properties(pd);
        let device_memory_bytes = memory
            .memory_heaps_as_slice()
            .iter()
            .filter(|h| h.flags.contains(vk::MemoryHeapFlags::DEVICE_LOCAL))
            .map(|h| h.size)
            .max()
            .unwrap_or(0);
        let name = props.device_name_as_c_str().map(|s| s.to_string_lossy().into_owned());
        let ray_query = ray_query_supported(instance, pd);
        let driver_name = driver.driver_info_as_c_str().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
        DeviceInfo {
            index,
            name: name.unwrap_or_else(|_| "unnamed device".into()),
            device_type: props.device_type,
            api_version: props.api_version,
            driver: driver_name,
            max_storage_buffer_range: props.limits.max_storage_buffer_range,
            max_per_stage_storage_buffers: props.limits.max_per_stage_descriptor_storage_buffers,
            max_uniform_buffer_range: props.limits.max_uniform_buffer_range,
            max_per_stage_uniform_buffers: props.limits.max_per_stage_descriptor_uniform_buffers,
            max_compute_workgroup_count: props.limits.max_compute_work_group_count,
            max_workgroup_threads: props
                .limits
                .max_compute_work_group_invocations
                .min(props.limits.max_compute_work_group_size[0]),
            timestamp_period_ns: props.limits.timestamp_period,
            shader_float64: features.shader_float64 == vk::TRUE,
            vendor_id: props.vendor_id,
            device_id: props.device_id,
            pipeline_cache_uuid: props.pipeline_cache_uuid,
            device_memory_bytes,
            ray_query,
            usable: has_compute && props.api_version >= vk::API_VERSION_1_3,
        }
    }
}

/// The device extensions the ray-query backend needs.
const RAY_QUERY_EXTENSIONS: [&CStr; 3] =
    [ash::khr::acceleration_structure::NAME, ash::khr::ray_query::NAME, ash::khr::deferred_host_operations::NAME];

/// Whether a device has the extensions and features of the ray-query backend.
fn ray_query_supported(instance: &ash::Instance, pd: vk::PhysicalDevice) -> bool {
    // SAFETY: queries on a physical device enumerated from this instance.
    unsafe {
        let Ok(extensions) = instance.enumerate_device_extension_properties(pd) else {
            return false;
        };
        let has = |name: &CStr| extensions.iter().any(|e| e.extension_name_as_c_str().is_ok_and(|n| n == name));
        if !RAY_QUERY_EXTENSIONS.iter().all(|n| has(n)) {
            return false;
        }
        let mut accel = vk::PhysicalDeviceAccelerationStructureFeaturesKHR::default();
        let mut query = vk::PhysicalDeviceRayQueryFeaturesKHR::default();
        let mut v12 = vk::PhysicalDeviceVulkan12Features::default();
        let mut features =
            vk::PhysicalDeviceFeatures2::default().push_next(&mut accel).push_next(&mut query).push_next(&mut v12);
        instance.get_physical_device_features2(pd, &mut features);
        accel.acceleration_structure == vk::TRUE && query.ray_query == vk::TRUE && v12.buffer_device_address == vk::TRUE
    }
}

/// Every Vulkan device on this machine, usable or not, in enumeration order.
pub fn list_devices() -> Result<Vec<DeviceInfo>> {
    let entry = load_entry(None)?;
    let instance = create_instance(&entry, false)?;
    let result = physical_devices(&instance)
        .map(|pds| pds.iter().enumerate().map(|(i, &pd)| describe(&instance, i, pd)).collect());
    // SAFETY: nothing else uses the instance; the entry (the loader) outlives the call.
    unsafe { instance.destroy_instance(None) };
    drop(entry);
    result
}

fn choose(devices: &[DeviceInfo], choice: &DeviceChoice) -> Result<usize> {
    let listing = || {
        let lines: Vec<String> = devices
            .iter()
            .map(|d| {
                let unusable = if d.usable { "" } else { ", unusable: needs Vulkan 1.3" };
                format!("  {}: {} ({}, Vulkan {}{unusable})", d.index, d.name, d.type_name(), d.api_version_string())
            })
            .collect();
        format!("choose one of the devices here by its index or part of its name:\n{}", lines.join("\n"))
    };
    if devices.is_empty() {
        return Err(Error::NoDevice(format!("the Vulkan loader found no device: {INSTALL_HINT}")));
    }
    let pick = match choice {
        DeviceChoice::Best => devices.iter().filter(|d| d.usable).min_by_key(|d| d.rank()),
        DeviceChoice::Index(i) => devices.get(*i),
        DeviceChoice::Name(n) => {
            let n = n.to_lowercase();
            devices.iter().find(|d| d.name.to_lowercase().contains(&n))
        }
    };
    match (pick, choice) {
        (Some(d), _) if d.usable => Ok(d.index),
        (_, DeviceChoice::Best) => Err(Error::NoDevice(format!(
            "no usable device: raywave needs Vulkan 1.3 and a compute queue; {}",
            listing()
        ))),
        (Some(d), _) => Err(Error::DeviceChoice(format!(
            "device {} ({}) cannot be used: raywave needs Vulkan 1.3 and a compute queue; {}",
            d.index,
            d.name,
            listing()
        ))),
        (None, DeviceChoice::Index(i)) => Err(Error::DeviceChoice(format!("there is no device {i}; {}", listing()))),
        (None, DeviceChoice::Name(n)) => {
            Err(Error::DeviceChoice(format!("no device's name contains \"{n}\"; {}", listing())))
        }
    }
}

impl Context {
    pub fn new(options: &ContextOptions) -> Result<Context> {
        let validation =
            options.validation.unwrap_or_else(|| std::env::var("RAYWAVE_VALIDATION").is_ok_and(|v| v == "1"));
        let entry = load_entry(options.cpu_lanes)?;
        let instance = create_instance(&entry, validation)?;
        // From here on a failure must destroy the instance: build step by step. The entry
        // (the loaded Vulkan loader library) must outlive the instance: dropping it first
        // unloads the library that vkDestroyInstance lives in (a crash on every error
        // path, as a bad --device once showed).
        match Self::with_instance(&entry, instance.clone(), validation, &options.device) {
            Ok(mut ctx) => {
                let inner = Arc::get_mut(&mut ctx.inner).expect("a context just made is not shared");
                if let Some(max) = options.max_scene_binding_bytes {
                    inner.scene_binding_bytes = inner.scene_binding_bytes.min(max.max(16));
                }
                if !options.uniform_tables.unwrap_or_else(|| inner.info.is_cpu()) {
                    inner.scene_uniform_bytes = 0;
                }
                Ok(ctx)
            }
            Err(e) => {
                // SAFETY: with_instance destroyed whatever it created before failing; the
                // entry is still loaded.
                unsafe { instance.destroy_instance(None) };
                drop(entry);
                Err(e)
            }
        }
    }

    fn with_instance(
        entry: &ash::Entry,
        instance: ash::Instance,
        validation: bool,
        choice: &DeviceChoice,
    ) -> Result<Context> {
        // SAFETY: all calls below use handles created here, in order; on failure what was
        // created is destroyed before returning.
        unsafe {
            let debug = if validation {
                let loader = ash::ext::debug_utils::Instance::new(entry, &instance);
                let info = vk::DebugUtilsMessengerCreateInfoEXT::default()
                    .message_severity(
                        vk::DebugUtilsMessageSeverityFlagsEXT::ERROR | vk::DebugUtilsMessageSeverityFlagsEXT::WARNING,
                    )
                    .message_type(
                        vk::DebugUtilsMessageTypeFlagsEXT::VALIDATION | vk::DebugUtilsMessageTypeFlagsEXT::GENERAL,
                    )
                    .pfn_user_callback(Some(debug_callback));
                let messenger = loader
                    .create_debug_utils_messenger(&info, None)
                    .map_err(vk_call("vkCreateDebugUtilsMessengerEXT"))?;
                Some((loader, messenger))
            } else {
                None
            };
            let destroy_debug = |debug: &Option<(ash::ext::debug_utils::Instance, _)>| {
                if let Some((loader, m)) = debug {
                    loader.destroy_debug_utils_messenger(*m, None);
                }
            };
            let pds = match physical_devices(&instance) {
                Ok(p) => p,
                Err(e) => {
                    destroy_debug(&debug);
                    return Err(e);
                }
            };
            let infos: Vec<DeviceInfo> = pds.iter().enumerate().map(|(i, &pd)| describe(&instance, i, pd)).collect();
            let index = match choose(&infos, choice) {
                Ok(i) => i,
                Err(e) => {
                    destroy_debug(&debug);
                    return Err(e);
                }
            };
            let physical = pds[index];
            let info = infos[index].clone();
            let families = instance.get_physical_device_queue_family_properties(physical);
            let queue_family = families
                .iter()
                .position(|q| q.queue_flags.contains(vk::QueueFlags::COMPUTE))
                .expect("usable devices have a compute queue") as u32;
            let timestamps = families[queue_family as usize].timestamp_valid_bits > 0;
            let priorities = [1.0f32];
            let queue_info =
                [vk::DeviceQueueCreateInfo::default().queue_family_index(queue_family).queue_priorities(&priorities)];
            let features = vk::PhysicalDeviceFeatures::default().shader_float64(info.shader_float64);
            // Where the device has them, the ray-query backend's extensions and features
            // (buffer device addresses for acceleration-structure builds).
            let mut accel_features =
                vk::PhysicalDeviceAccelerationStructureFeaturesKHR::default().acceleration_structure(true);
            let mut query_features = vk::PhysicalDeviceRayQueryFeaturesKHR::default().ray_query(true);
            let mut v12_features = vk::PhysicalDeviceVulkan12Features::default().buffer_device_address(true);
            let extension_names: Vec<*const std::ffi::c_char> =
                RAY_QUERY_EXTENSIONS.iter().map(|n| n.as_ptr()).collect();
            let mut device_info =
                vk::DeviceCreateInfo::default().queue_create_infos(&queue_info).enabled_features(&features);
            if info.ray_query {
                device_info = device_info
                    .enabled_extension_names(&extension_names)
                    .push_next(&mut accel_features)
                    .push_next(&mut query_features)
                    .push_next(&mut v12_features);
            }
            let device = match instance.create_device(physical, &device_info, None) {
                Ok(d) => d,
                Err(e) => {
                    destroy_debug(&debug);
                    return Err(Error::Vulkan { call: "vkCreateDevice", result: e });
                }
            };
            let queue = device.get_device_queue(queue_family, 0);
            let accel = info.ray_query.then(|| ash::khr::acceleration_structure::Device::new(&instance, &device));
            let allocator = match Allocator::new(&AllocatorCreateDesc {
                instance: instance.clone(),
                device: device.clone(),
                physical_device: physical,
                debug_settings: Default::default(),
                buffer_device_address: info.ray_query,
                allocation_sizes: Default::default(),
            }) {
                Ok(a) => a,
                Err(e) => {
                    device.destroy_device(None);
                    destroy_debug(&debug);
                    return Err(Error::Allocation(e.to_string()));
                }
            };
            Ok(Context {
                inner: Arc::new(Inner {
                    _entry: entry.clone(),
                    instance,
                    debug,
                    physical,
                    device,
                    accel,
                    queue: Mutex::new(queue),
                    queue_family,
                    allocator: ManuallyDrop::new(Mutex::new(allocator)),
                    scene_binding_bytes: info.max_storage_buffer_range,
                    scene_uniform_bytes: info.max_uniform_buffer_range.min(MAX_UNIFORM_TABLE_BYTES),
                    info,
                    pipeline_cache: Mutex::new(None),
                    timestamps,
                    kernel_times: Mutex::new(None),
                }),
            })
        }
    }

    /// Time every kernel dispatch on the device from now on (timestamps written around
    /// each; a kernel's first dispatch, lavapipe's compile, is left out), or stop;
    /// starting clears what was summed. Recordings begun before the call are not timed.
    /// Returns false where the queue has no timestamps (nothing is timed then).
    pub fn time_kernels(&self, on: bool) -> bool {
        let mut times = self.inner.kernel_times.lock().unwrap_or_else(|e| e.into_inner());
        *times = (on && self.inner.timestamps).then(Vec::new);
        times.is_some() || !on
    }

    /// The device time of each kernel dispatched since `time_kernels(true)`, in the order
    /// they first ran; empty when timing is off.
    pub fn kernel_times(&self) -> Vec<KernelTime> {
        self.inner.kernel_times.lock().unwrap_or_else(|e| e.into_inner()).clone().unwrap_or_default()
    }

    pub fn info(&self) -> &DeviceInfo {
        &self.inner.info
    }

    /// The most bytes one binding of a scene array holds before the array is split: the
    /// device's maxStorageBufferRange, or less (`ContextOptions::max_scene_binding_bytes`).
    pub fn scene_binding_bytes(&self) -> u32 {
        self.inner.scene_binding_bytes
    }

    /// The most bytes of a read-only scene array bound as a uniform buffer (a WGSL
    /// `var<uniform>` array of fixed length), or 0 where none is
    /// (`ContextOptions::uniform_tables`): the device's maxUniformBufferRange, at most
    /// `MAX_UNIFORM_TABLE_BYTES`.
    pub fn scene_uniform_bytes(&self) -> u32 {
        self.inner.scene_uniform_bytes
    }

    /// Whether the validation layer is on for this context.
    pub fn validation_enabled(&self) -> bool {
        self.inner.debug.is_some()
    }

    /// Bytes of GPU memory this context's allocator holds now (all live buffers).
    pub fn allocated_bytes(&self) -> u64 {
        let alloc = self.inner.allocator.lock().expect("allocator lock");
        alloc.generate_report().total_allocated_bytes
    }
}
