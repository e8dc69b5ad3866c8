//! `strahl selftest`: the hard-case suite (`strahl::robust::selftest`, HARD_CASES.md 1–24) on the
//! CPU reference and on this machine's Vulkan driver, one line per case and variant.

use strahl::gpu::{Context, ContextOptions};
use strahl::robust::selftest::{case_heading, run_case, variants, Backend, Size, CASES};
use strahl::Error;

#[derive(clap::Args)]
pub struct SelftestArgs {
    /// The document's full sizes (up to 1e6 rays per case) instead of the CI sizes.
    #[arg(long)]
    full: bool,
    /// Run only these cases (1..=24); repeatable.
    #[arg(long = "case")]
    cases: Vec<u32>,
    /// Skip the CPU reference (GPU only).
    #[arg(long)]
    gpu_only: bool,
    /// Skip the GPU (CPU reference only; needs no Vulkan driver).
    #[arg(long)]
    cpu_only: bool,
    /// Also run the fast variant (Möller–Trumbore, no slab margin, fixed epsilon), whose
    /// failures are expected and reported but do not fail the command.
    #[arg(long)]
    fast: bool,
    /// Vulkan device index (see `strahl info`).
    #[arg(long)]
    device: Option<usize>,
}

pub fn run(a: SelftestArgs) -> Result<(), Error> {
    let cases: Vec<u32> = if a.cases.is_empty() { (1..=CASES.len() as u32).collect() } else { a.cases.clone() };
    if let Some(bad) = cases.iter().find(|&&c| c == 0 || c as usize > CASES.len()) {
        return Err(Error::Invalid(format!("no hard case {bad}; cases are 1..={}", CASES.len())));
    }
    let size = if a.full { Size::Full } else { Size::Ci };
    let ctx = if a.cpu_only { None } else { Some(Context::new(&ContextOptions { device_index: a.device, validation: false })?) };
    if let Some(ctx) = &ctx {
        println!("device: {} (shaderFloat64: {})", ctx.info.name, ctx.info.shader_float64);
    }
    let mut backends = Vec::new();
    if !a.gpu_only {
        backends.push(Backend::Cpu);
    }
    if let Some(ctx) = &ctx {
        backends.push(Backend::Gpu(ctx));
    }
    let mut failed = Vec::new();
    let mut not_run = Vec::new();
    let mut total = 0;
    for backend in backends {
        for &case in &cases {
            for (name, r) in variants() {
                if name != "robust" && !a.fast {
                    continue;
                }
                // A case this device cannot run (lavapipe's loop limiter ending a 100000-triangle
                // leaf, or memory) is reported and counted, not passed and not a failure of the
                // robust variants: the rest of the suite still runs.
                let robust = name == "robust";
                let who = || format!("{case} {} ({})", CASES[case as usize - 1], backend.name());
                match run_case(case, backend, name, &r, size) {
                    Err(Error::TooBig(why)) if matches!(backend, Backend::Gpu(_)) => {
                        println!("{} NOT RUN on this device: {why}", case_heading(case, backend.name(), name));
                        if robust {
                            not_run.push(who());
                        }
                    }
                    o => {
                        let o = o?;
                        println!("{o}");
                        if robust && !o.pass {
                            failed.push(who());
                        }
                    }
                }
                total += robust as usize;
            }
        }
    }
    if failed.is_empty() && not_run.is_empty() {
        println!("all {total} hard cases pass with the robust defaults");
        Ok(())
    } else if failed.is_empty() {
        println!("{} of {total} hard cases pass with the robust defaults; {} could not run on this device: {}",
            total - not_run.len(), not_run.len(), not_run.join(", "));
        Ok(())
    } else {
        Err(Error::Invalid(format!("{} of {total} hard cases failed: {}", failed.len(), failed.join(", "))))
    }
}
