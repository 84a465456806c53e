use softpose_core::{Error, Result};

/// A wgpu device and queue. Headless: on a machine without a GPU, Mesa's lavapipe (the software
/// Vulkan driver) serves; the same code runs unchanged on a real GPU. `WGPU_BACKEND` and
/// `WGPU_ADAPTER_NAME` choose among several adapters.
pub struct Gpu {
    /// The device every renderer creates its pipelines and buffers on.
    pub device: wgpu::Device,
    /// Its queue, for uploads and submissions.
    pub queue: wgpu::Queue,
    /// The adapter it came from (name, backend, device type).
    pub info: wgpu::AdapterInfo,
}

pub const NO_ADAPTER_HINT: &str = "no GPU adapter was found. On a machine without a GPU install \
    the software Vulkan driver (Debian/Ubuntu: `apt-get install -y mesa-vulkan-drivers \
    libvulkan1`); on a GPU machine install its Vulkan driver. `WGPU_BACKEND=gl` tries OpenGL \
    instead";

impl Gpu {
    /// Opens the adapter the environment chooses (or the default) and a device with its full
    /// limits; without one, the error says which driver to install.
    pub fn new() -> Result<Gpu> {
        let instance =
            wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle_from_env());
        let adapter = pollster::block_on(wgpu::util::initialize_adapter_from_env_or_default(
            &instance, None,
        ))
        .map_err(|e| Error::Gpu(format!("{NO_ADAPTER_HINT} ({e})")))?;
        let info = adapter.get_info();
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("softpose"),
            required_features: wgpu::Features::empty(),
            required_limits: adapter.limits(),
            ..Default::default()
        }))
        .map_err(|e| Error::Gpu(format!("the adapter {:?} refused a device: {e}", info.name)))?;
        Ok(Gpu {
            device,
            queue,
            info,
        })
    }

    /// One line for logs and reports, e.g. "llvmpipe (LLVM 15.0.6, 256 bits), Vulkan, Cpu".
    pub fn describe(&self) -> String {
        format!(
            "{}, {:?}, {:?}",
            self.info.name, self.info.backend, self.info.device_type
        )
    }

    /// Creates a shader module, turning WGSL errors into an error naming the file.
    pub fn shader(&self, name: &str, source: &str) -> Result<wgpu::ShaderModule> {
        let scope = self.device.push_error_scope(wgpu::ErrorFilter::Validation);
        let module = self
            .device
            .create_shader_module(wgpu::ShaderModuleDescriptor {
                label: Some(name),
                source: wgpu::ShaderSource::Wgsl(source.into()),
            });
        if let Some(e) = pollster::block_on(scope.pop()) {
            return Err(Error::Gpu(format!("shader {name}: {e}")));
        }
        Ok(module)
    }

    /// Blocks until the GPU has finished all submitted work.
    pub fn wait(&self) -> Result<()> {
        self.device
            .poll(wgpu::PollType::Wait {
                submission_index: None,
                timeout: None,
            })
            .map(|_| ())
            .map_err(|e| Error::Gpu(format!("waiting for the GPU failed: {e}")))
    }
}
