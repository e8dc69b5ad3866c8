//! `strahl view`: a live window onto a progressive render (the `viewer` cargo feature).
//!
//! The viewer is an embedding host like any other: it creates a [`Context`] with the surface and
//! swapchain extensions, records strahl's pass with [`Renderer::record`] into an 8-bit storage
//! image of its own every frame, blits that into the swapchain image and presents it. Camera
//! motion changes the request's camera, which restarts the accumulation; keys switch the
//! acceleration structure, node memory, ray assignment and sort scope, bounces, effects and
//! exposure live.
//!
//! Mouse: left drag orbits, right drag or the wheel dollies, middle or shift+left drag pans.
//! Keys: W/A/S/D/Q/E or the arrows fly; 1–4 switch the acceleration structure (bih, faces,
//! objects, linear); N toggles node memory (storage, uniform); O cycles the ray assignment
//! (tiles, bounce, bitpath, morton, terminate, material, compact: `--assign` of `strahl
//! render`); L cycles its sort scope (global, local, ballot); `[` and `]` change bounces; F toggles
//! effects (auto, all); `-` and `=` change exposure (without restarting); R restarts; C resets
//! the camera; Esc quits. The title bar shows the scene, accel, node memory, assignment,
//! bounces, effects, samples per pixel, ms/frame and Mrays/s.
//!
//! One frame is in flight at a time, so scene updates, resizes and the ray-counter readback for
//! the title bar happen while strahl is idle, as the embedding contract requires.

mod camera;
mod swapchain;

use std::path::PathBuf;
use std::time::{Duration, Instant};

use raw_window_handle::{HasDisplayHandle, HasWindowHandle};
use winit::application::ApplicationHandler;
use winit::event::{ElementState, MouseButton, MouseScrollDelta, WindowEvent};
use winit::event_loop::{ActiveEventLoop, ControlFlow, EventLoop};
use winit::keyboard::{Key, NamedKey};
use winit::window::{Window, WindowId};

use crate::embed::FrameRequest;
use crate::error::{Error, Result, VkContext};
use crate::gpu::{Context, ContextExtensions, ContextOptions};
use crate::render::sort::SortScope;
use crate::render::{Accel, Assign, NodeMemory, Renderer, SceneData, Variant};
use crate::scene::effects::EffectMode;
use crate::scene::Camera;

use camera::OrbitCamera;
use swapchain::Presenter;

/// What `strahl view` shows and how.
#[derive(Clone, Debug)]
pub struct ViewOptions {
    /// Shown in the title bar.
    pub title: String,
    /// Initial window width in pixels.
    pub width: u32,
    /// Initial window height in pixels.
    pub height: u32,
    /// Initial camera.
    pub camera: Camera,
    /// Initial bounces (keys `[` and `]` change them).
    pub bounces: u32,
    /// Seed of the per-pixel random streams.
    pub seed: u32,
    /// Initial acceleration structure (keys 1-4).
    pub accel: Accel,
    /// Initial node memory (key N).
    pub nodes: NodeMemory,
    /// Initial effect mode (key F).
    pub effects: EffectMode,
    /// Exposure in stops (keys `-` and `=` change it).
    pub exposure: f32,
    /// Samples per pixel added each displayed frame.
    pub samples_per_frame: u32,
    /// Stop accumulating after this many samples per pixel (None: never).
    pub frames: Option<u32>,
    /// Once `frames` are accumulated, write what the window shows (the presented swapchain
    /// image, read back) to this PNG and exit (after `hold`). A change during the hold restarts
    /// the accumulation; the screenshot is then written again once it has converged, and the
    /// hold starts over.
    pub screenshot: Option<PathBuf>,
    /// With `screenshot`: keep showing the finished image this long before exiting.
    pub hold: Duration,
    /// Vulkan device index (see `strahl info`).
    pub device_index: Option<usize>,
}

/// Opens a window on `data` and runs until it is closed (or the screenshot is written).
pub fn run(data: SceneData, options: ViewOptions) -> Result<()> {
    let event_loop = EventLoop::new().map_err(|e| Error::NoDevice(format!("cannot open a window: {e}")))?;
    let display = event_loop.display_handle().map_err(|e| Error::NoDevice(format!("no display: {e}")))?.as_raw();
    let surface_extensions = ash_window::enumerate_required_extensions(display).vk("enumerating surface extensions")?;
    // SAFETY: ash-window returns pointers to static, NUL-terminated extension names.
    let instance: Vec<&'static std::ffi::CStr> = surface_extensions.iter().map(|&p| unsafe { std::ffi::CStr::from_ptr(p) }).collect();
    let extensions = ContextExtensions { instance, device: vec![ash::khr::swapchain::NAME] };
    let ctx = Context::with_extensions(&ContextOptions { device_index: options.device_index, validation: false }, &extensions)?;
    let mut renderer = Renderer::new(&ctx, data)?;
    renderer.set_effect_mode(options.effects);
    if let Some(dir) = crate::gpu::pipeline_cache::default_dir() {
        if let Err(e) = renderer.use_disk_cache(&dir) {
            log::warn!("pipeline cache in {}: {e}", dir.display());
        }
    }
    let counter = ctx.validation_counter();
    let mut app = Viewer::new(&ctx, renderer, options);
    let ran = event_loop.run_app(&mut app).map_err(|e| Error::NoDevice(format!("window event loop: {e}")));
    let result = app.error.take();
    app.shutdown();
    drop(app);
    drop(ctx);
    // After teardown, so objects left alive at vkDestroyDevice count too.
    if let Some(c) = counter {
        let (errors, warnings) = (c.errors.load(std::sync::atomic::Ordering::Relaxed), c.warnings.load(std::sync::atomic::Ordering::Relaxed));
        println!("strahl view: validation errors {errors}, warnings {warnings}");
    }
    ran?;
    match result {
        Some(e) => Err(e),
        None => Ok(()),
    }
}

/// Title-bar statistics over the last half second.
struct Stats {
    since: Instant,
    frames: u32,
}

struct Viewer<'c> {
    ctx: &'c Context,
    renderer: Renderer<'c>,
    options: ViewOptions,
    window: Option<Window>,
    presenter: Option<Presenter>,
    camera: OrbitCamera,
    accel: Accel,
    nodes: NodeMemory,
    /// Ray assignment and sort scope (keys O and L), set on the renderer as they change.
    assign: Assign,
    scope: SortScope,
    bounces: u32,
    effects: EffectMode,
    exposure: f32,
    /// Samples per pixel shown now.
    frames: u32,
    stats: Stats,
    mouse: Option<(f64, f64)>,
    buttons: [bool; 3],
    shift: bool,
    screenshot_done: Option<Instant>,
    error: Option<Error>,
}

impl<'c> Viewer<'c> {
    fn new(ctx: &'c Context, renderer: Renderer<'c>, options: ViewOptions) -> Viewer<'c> {
        let camera = OrbitCamera::new(options.camera, renderer.data().bounds);
        Viewer {
            ctx,
            camera,
            accel: options.accel,
            nodes: options.nodes,
            assign: renderer.assignment(),
            scope: renderer.sort_scope(),
            bounces: options.bounces,
            effects: options.effects,
            exposure: options.exposure,
            renderer,
            options,
            window: None,
            presenter: None,
            frames: 0,
            stats: Stats { since: Instant::now(), frames: 0 },
            mouse: None,
            buttons: [false; 3],
            shift: false,
            screenshot_done: None,
            error: None,
        }
    }

    fn fail(&mut self, event_loop: &ActiveEventLoop, e: Error) {
        if self.error.is_none() {
            self.error = Some(e);
        }
        event_loop.exit();
    }

    fn converged(&self) -> bool {
        self.options.frames.is_some_and(|n| self.frames >= n)
    }

    fn request(&self) -> FrameRequest {
        let variant = Variant { accel: self.accel, nodes: self.nodes, ..Variant::default() };
        let samples = match self.options.frames {
            Some(n) => self.options.samples_per_frame.min(n.saturating_sub(self.frames)),
            None => self.options.samples_per_frame,
        };
        FrameRequest { camera: self.camera.camera(), bounces: self.bounces, seed: self.options.seed, variant, samples, exposure: self.exposure, tone_map: true }
    }

    /// Says what changed on stdout (the window test reads it) and restarts the accumulation.
    fn changed(&mut self, what: String) {
        println!("strahl view: {what}");
        self.frames = 0;
        if let Some(w) = &self.window {
            w.request_redraw();
        }
    }

    fn key(&mut self, event_loop: &ActiveEventLoop, key: &Key) {
        let step = 0.05 * self.camera.scale();
        match key {
            Key::Named(NamedKey::Escape) => event_loop.exit(),
            Key::Character(c) => match c.as_str() {
                "1" | "2" | "3" | "4" => {
                    self.accel = Accel::ALL[c.parse::<usize>().unwrap() - 1];
                    self.changed(format!("accel {}", self.accel.name()));
                }
                "n" => {
                    let fits = self.renderer.data().nodes.len() <= crate::layout::limits::UNIFORM_NODES as usize;
                    if self.nodes == NodeMemory::Storage && !fits {
                        println!("strahl view: nodes stay in storage: the BIH exceeds the uniform buffer");
                        return;
                    }
                    self.nodes = if self.nodes == NodeMemory::Storage { NodeMemory::Uniform } else { NodeMemory::Storage };
                    self.changed(format!("nodes {:?}", self.nodes).to_lowercase());
                }
                "[" => {
                    self.bounces = self.bounces.saturating_sub(1);
                    self.changed(format!("bounces {}", self.bounces));
                }
                "]" => {
                    self.bounces = (self.bounces + 1).min(64);
                    self.changed(format!("bounces {}", self.bounces));
                }
                // The renderer takes the new assignment at the next `record`, which runs after
                // the frame in flight has finished (`draw` waits for it), as `record` requires
                // of the first reassigning call.
                "o" => {
                    let next = (Assign::ALL.iter().position(|&a| a == self.assign).unwrap_or(0) + 1) % Assign::ALL.len();
                    // A reassigning dispatch runs its workgroups in a row (render.comp): refuse,
                    // and stay, where the window has more tiles than one dispatch row may hold.
                    let tile = self.request().variant.tile;
                    if let (Some(p), true) = (&self.presenter, Assign::ALL[next] != Assign::Tiles) {
                        let e = p.extent();
                        let groups = (e.width * e.height).div_ceil(tile.0 * tile.1);
                        // SAFETY: a property query on the context's own physical device.
                        let limit = unsafe { self.ctx.instance.get_physical_device_properties(self.ctx.physical_device) }.limits.max_compute_work_group_count[0];
                        if groups > limit {
                            println!("strahl view: assignment stays tiles: {}x{} needs {groups} workgroups in one row, the device takes {limit}", e.width, e.height);
                            return;
                        }
                    }
                    self.assign = Assign::ALL[next];
                    self.renderer.set_assignment(self.assign, self.scope);
                    self.renderer.restart();
                    self.changed(format!("assign {}", self.assignment_name()));
                }
                "l" => {
                    let next = (SortScope::ALL.iter().position(|&s| s == self.scope).unwrap_or(0) + 1) % SortScope::ALL.len();
                    self.scope = SortScope::ALL[next];
                    self.renderer.set_assignment(self.assign, self.scope);
                    self.renderer.restart();
                    self.changed(format!("assign {}", self.assignment_name()));
                }
                "f" => {
                    self.effects = if self.effects == EffectMode::Auto { EffectMode::All } else { EffectMode::Auto };
                    self.renderer.set_effect_mode(self.effects);
                    self.changed(format!("effects {}", self.effects.name()));
                }
                // Exposure only changes the resolve: the accumulation goes on.
                "-" | "=" | "+" => {
                    self.exposure += if c.as_str() == "-" { -0.5 } else { 0.5 };
                    println!("strahl view: exposure {}", self.exposure);
                    if let Some(w) = &self.window {
                        w.request_redraw();
                    }
                }
                "r" => {
                    self.renderer.restart();
                    self.changed("restart".into());
                }
                "c" => {
                    self.camera = OrbitCamera::new(self.options.camera, self.renderer.data().bounds);
                    self.changed("camera reset".into());
                }
                "w" => self.fly(glam::Vec3::new(0.0, 0.0, step)),
                "s" => self.fly(glam::Vec3::new(0.0, 0.0, -step)),
                "a" => self.fly(glam::Vec3::new(-step, 0.0, 0.0)),
                "d" => self.fly(glam::Vec3::new(step, 0.0, 0.0)),
                "q" => self.fly(glam::Vec3::new(0.0, -step, 0.0)),
                "e" => self.fly(glam::Vec3::new(0.0, step, 0.0)),
                _ => {}
            },
            Key::Named(NamedKey::ArrowUp) => self.fly(glam::Vec3::new(0.0, 0.0, step)),
            Key::Named(NamedKey::ArrowDown) => self.fly(glam::Vec3::new(0.0, 0.0, -step)),
            Key::Named(NamedKey::ArrowLeft) => self.fly(glam::Vec3::new(-step, 0.0, 0.0)),
            Key::Named(NamedKey::ArrowRight) => self.fly(glam::Vec3::new(step, 0.0, 0.0)),
            _ => {}
        }
    }

    /// The strategy, with its sort scope where it sorts: "tiles", "morton global", ...
    fn assignment_name(&self) -> String {
        match self.assign {
            Assign::Tiles => "tiles".into(),
            a => format!("{} {}", a.name(), self.scope.name()),
        }
    }

    fn fly(&mut self, local: glam::Vec3) {
        self.camera.fly(local);
        self.changed("camera moved".into());
    }

    fn update_title(&mut self) {
        let elapsed = self.stats.since.elapsed().as_secs_f64();
        if elapsed < 0.5 {
            return;
        }
        let rays = match self.renderer.take_ray_counts() {
            Ok(r) => r.total(),
            Err(e) => {
                log::warn!("ray counters: {e}");
                0
            }
        };
        let ms = if self.stats.frames > 0 { elapsed * 1e3 / self.stats.frames as f64 } else { 0.0 };
        let title = format!(
            "strahl view: {} | {} {} | assign {} | {} bounces | effects {} | {} spp | {:.1} ms/frame | {:.2} Mrays/s",
            self.options.title, self.accel.name(), format!("{:?}", self.nodes).to_lowercase(), self.assignment_name(), self.bounces,
            self.effects.name(), self.frames, ms, rays as f64 / elapsed / 1e6
        );
        if let Some(w) = &self.window {
            w.set_title(&title);
        }
        self.stats = Stats { since: Instant::now(), frames: 0 };
    }

    fn draw(&mut self, event_loop: &ActiveEventLoop) -> Result<()> {
        let Some(window) = &self.window else { return Ok(()) };
        let size = window.inner_size();
        let Some(presenter) = &mut self.presenter else { return Ok(()) };
        if size.width == 0 || size.height == 0 {
            return Ok(()); // minimised: nothing to show, nothing to render
        }
        presenter.wait_idle_frame(self.ctx)?;
        if presenter.needs_rebuild(size.width, size.height) {
            presenter.rebuild(self.ctx, size.width, size.height)?;
            self.renderer.release_targets()?;
            self.renderer.resize(presenter.extent())?;
            self.frames = 0;
            println!("strahl view: resized to {}x{}", presenter.extent().width, presenter.extent().height);
        }
        self.update_title();
        let request = self.request();
        // Whenever the accumulation reaches `frames` from below: the first time, and again after
        // a change (a key, the mouse, a resize) restarted it during the hold.
        let screenshot = self.options.screenshot.is_some()
            && self.options.frames.is_some_and(|n| self.frames < n && self.frames + request.samples >= n);
        let presenter = self.presenter.as_mut().expect("checked above");
        let frames = presenter.frame(self.ctx, &mut self.renderer, &request, screenshot)?;
        if let Some(f) = frames {
            self.frames = f;
            self.stats.frames += 1;
        }
        if screenshot && frames.is_some() {
            let path = self.options.screenshot.clone().expect("checked above");
            presenter.save_screenshot(self.ctx, &path)?;
            println!("strahl view: screenshot {} after {} frames", path.display(), self.frames);
            self.screenshot_done = Some(Instant::now());
        }
        if let Some(t) = self.screenshot_done {
            // Not while a restarted accumulation is still on its way to the next screenshot.
            if t.elapsed() >= self.options.hold && self.converged() {
                event_loop.exit();
            }
        }
        Ok(())
    }
}

impl ApplicationHandler for Viewer<'_> {
    fn resumed(&mut self, event_loop: &ActiveEventLoop) {
        if self.window.is_some() {
            return;
        }
        let attributes = Window::default_attributes()
            .with_title(format!("strahl view: {}", self.options.title))
            .with_inner_size(winit::dpi::PhysicalSize::new(self.options.width, self.options.height));
        let made = event_loop.create_window(attributes).map_err(|e| Error::NoDevice(format!("cannot create a window: {e}"))).and_then(|window| {
            let display = window.display_handle().map_err(|e| Error::NoDevice(format!("no display handle: {e}")))?.as_raw();
            let handle = window.window_handle().map_err(|e| Error::NoDevice(format!("no window handle: {e}")))?.as_raw();
            let size = window.inner_size();
            let presenter = Presenter::new(self.ctx, display, handle, size.width.max(1), size.height.max(1))?;
            Ok((window, presenter))
        });
        match made {
            Ok((window, presenter)) => {
                if let Err(e) = self.renderer.release_targets().and_then(|_| self.renderer.resize(presenter.extent())) {
                    return self.fail(event_loop, e);
                }
                println!("strahl view: window {}x{} on {}", presenter.extent().width, presenter.extent().height, self.ctx.info.name);
                self.window = Some(window);
                self.presenter = Some(presenter);
            }
            Err(e) => self.fail(event_loop, e),
        }
    }

    fn window_event(&mut self, event_loop: &ActiveEventLoop, _id: WindowId, event: WindowEvent) {
        match event {
            WindowEvent::CloseRequested => event_loop.exit(),
            WindowEvent::Resized(_) => {
                if let Some(w) = &self.window {
                    w.request_redraw();
                }
            }
            WindowEvent::RedrawRequested => {
                if let Err(e) = self.draw(event_loop) {
                    self.fail(event_loop, e);
                }
            }
            WindowEvent::ModifiersChanged(m) => self.shift = m.state().shift_key(),
            WindowEvent::KeyboardInput { event, .. } if event.state == ElementState::Pressed => {
                let key = event.logical_key.clone();
                self.key(event_loop, &key);
            }
            WindowEvent::MouseInput { state, button, .. } => {
                let i = match button {
                    MouseButton::Left => 0,
                    MouseButton::Right => 1,
                    MouseButton::Middle => 2,
                    _ => return,
                };
                self.buttons[i] = state == ElementState::Pressed;
            }
            WindowEvent::CursorMoved { position, .. } => {
                let (x, y) = (position.x, position.y);
                if let Some((px, py)) = self.mouse {
                    let (dx, dy) = ((x - px) as f32, (y - py) as f32);
                    let moved = if self.buttons[2] || (self.buttons[0] && self.shift) {
                        self.camera.pan(dx, dy);
                        true
                    } else if self.buttons[0] {
                        self.camera.orbit(dx, dy);
                        true
                    } else if self.buttons[1] {
                        self.camera.dolly(dy * 0.01);
                        true
                    } else {
                        false
                    };
                    if moved {
                        self.frames = 0;
                        if let Some(w) = &self.window {
                            w.request_redraw();
                        }
                    }
                }
                self.mouse = Some((x, y));
            }
            WindowEvent::MouseWheel { delta, .. } => {
                let lines = match delta {
                    MouseScrollDelta::LineDelta(_, y) => y,
                    MouseScrollDelta::PixelDelta(p) => p.y as f32 / 40.0,
                };
                self.camera.dolly(-lines * 0.1);
                self.frames = 0;
                if let Some(w) = &self.window {
                    w.request_redraw();
                }
            }
            _ => {}
        }
    }

    fn about_to_wait(&mut self, event_loop: &ActiveEventLoop) {
        // Accumulating (or holding the finished image for the screenshot's hold): keep drawing.
        let busy = !self.converged() || self.screenshot_done.is_some();
        if busy {
            event_loop.set_control_flow(ControlFlow::Poll);
            if let Some(w) = &self.window {
                w.request_redraw();
            }
        } else {
            event_loop.set_control_flow(ControlFlow::Wait);
        }
    }
}

impl Viewer<'_> {
    fn shutdown(&mut self) {
        if let Some(p) = self.presenter.take() {
            p.destroy(self.ctx);
        }
        self.window.take();
    }
}
