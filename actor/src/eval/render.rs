//! `actor render`: one evaluation episode (the policy's mean action, or the prior alone)
//! rendered offscreen and written as an H.264 MP4 or a GIF, without a display or an
//! ffmpeg binary.
//!
//! Rendering goes through mujoco-rs's `MjRenderer`, which opens an EGL pbuffer; on a
//! machine without a GPU, Mesa's software rasterizer (llvmpipe) serves it (Debian:
//! libegl1, libegl-mesa0, libgl1-mesa-dri; `scripts/setup.sh` installs them). The
//! camera tracks the trunk from its left side (the robot walks left to right). A frame
//! is taken after the reset and then every k-th control step, k = control rate / fps.
//!
//! MP4: openh264 encodes each frame (frame skipping off, so every frame is kept) and
//! the `mp4` crate muxes the NAL units (length-prefixed, SPS/PPS in the avcC box).
//! GIF: the `gif` crate, one quantized palette per frame, looping forever.

use crate::env::Go1Env;
use crate::eval::controller::EvalController;
use crate::eval::episodes::Controller;
use crate::eval::evaluate::resolve;
use crate::eval::pushes::{PushDirection, push_schedule};
use crate::eval::robustness_suite::Perturbation;
use common::command::Command;
use common::config::Config;
use common::policy_snapshot::TrainedPolicy;
use mujoco_rs::prelude::*;
use mujoco_rs::renderer::MjRenderer;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

/// What to render.
#[derive(Debug, Clone)]
pub(crate) struct RenderOptions {
    pub(crate) out: PathBuf,
    pub(crate) seconds: f64,
    pub(crate) width: u32,
    pub(crate) height: u32,
    /// Environment seed of the episode.
    pub(crate) seed: u64,
    /// Frames per second; `None`: the control rate.
    pub(crate) fps: Option<f64>,
    /// Push force in N (see `eval`); `None`: no pushes.
    pub(crate) push_newtons: Option<f64>,
    /// With `[command]`: the commands to follow, each from its start time (s), sorted; empty:
    /// the config's drawn commands.
    pub(crate) commands: Vec<(f64, Command)>,
}

/// Parse a command schedule "T:vx,vy,wz;T:vx,vy,wz;..." (start times in s, increasing).
pub(crate) fn parse_schedule(text: &str) -> anyhow::Result<Vec<(f64, Command)>> {
    let mut out: Vec<(f64, Command)> = Vec::new();
    for part in text.split(';').map(str::trim).filter(|p| !p.is_empty()) {
        let (t, c) = part.split_once(':').ok_or_else(|| {
            anyhow::anyhow!("--command-schedule entry {part:?} is not T:vx,vy,wz")
        })?;
        let t: f64 = t
            .trim()
            .parse()
            .map_err(|_| anyhow::anyhow!("--command-schedule: bad time in {part:?}"))?;
        let c = Command::parse(c).map_err(|e| anyhow::anyhow!("--command-schedule: {e}"))?;
        if !(t.is_finite() && t >= 0.0) || out.last().is_some_and(|(prev, _)| *prev >= t) {
            return Err(anyhow::anyhow!(
                "--command-schedule: times must be non-negative and increasing, got {part:?}"
            ));
        }
        out.push((t, c));
    }
    if out.is_empty() {
        return Err(anyhow::anyhow!("--command-schedule is empty"));
    }
    Ok(out)
}

/// What was written.
#[derive(Debug, Clone, serde::Serialize)]
pub(crate) struct RenderReport {
    pub(crate) out: PathBuf,
    pub(crate) format: &'static str,
    pub(crate) frames: usize,
    pub(crate) fps: f64,
    pub(crate) width: u32,
    pub(crate) height: u32,
    pub(crate) bytes: u64,
    /// Control steps simulated and whether the episode ended by a fall first.
    pub(crate) steps: usize,
    pub(crate) fell: bool,
    pub(crate) render_seconds: f64,
}

/// Output container, from the file name's extension.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Format {
    Mp4,
    Gif,
}

impl Format {
    pub(crate) fn of(path: &Path) -> anyhow::Result<Self> {
        match path
            .extension()
            .and_then(|e| e.to_str())
            .map(|e| e.to_ascii_lowercase())
            .as_deref()
        {
            Some("mp4") => Ok(Self::Mp4),
            Some("gif") => Ok(Self::Gif),
            _ => Err(anyhow::anyhow!(
                "{}: the output must end in .mp4 or .gif",
                path.display()
            )),
        }
    }
}

/// An offscreen renderer with the side-tracking camera.
pub(crate) struct Camera {
    renderer: MjRenderer,
}

impl Camera {
    /// Open the offscreen GL context for `env`'s model; the frame must fit the model's
    /// `<visual><global offwidth offheight>`.
    pub(crate) fn new(env: &mut Go1Env, width: u32, height: u32) -> anyhow::Result<Self> {
        let model = env.mj_data_mut().model().clone();
        let g = &model.vis().global;
        let file = env.config().model_path();
        if width == 0 || height == 0 || width % 2 == 1 || height % 2 == 1 {
            return Err(anyhow::anyhow!(
                "frame size {width}x{height}: width and height must be even and positive (H.264 4:2:0)"
            ));
        }
        if width > g.offwidth as u32 || height > g.offheight as u32 {
            return Err(anyhow::anyhow!(
                "frame size {width}x{height} exceeds the offscreen buffer {}x{} of model {} (<visual><global offwidth offheight>)",
                g.offwidth,
                g.offheight,
                file.display()
            ));
        }
        let trunk = model
            .name_to_id(MjtObjBase::mjOBJ_BODY, "trunk")
            .ok_or_else(|| anyhow::anyhow!("model {}: no body named `trunk`", file.display()))?;
        let mut cam = MjvCamera::new_tracking(trunk);
        // a free camera whose look-at point is moved to the trunk's origin before every
        // frame: the trunk is then at the image centre (a tracking camera looks at the
        // whole robot's centre of mass instead)
        cam.free();
        cam.distance = 1.6;
        cam.azimuth = 90.0;
        cam.elevation = -15.0;
        let renderer = MjRenderer::builder()
            .width(width)
            .height(height)
            .camera(cam)
            .build(&model)
            .map_err(|e| {
                anyhow::anyhow!(
                    "cannot open an offscreen OpenGL context (EGL): {e}; on Debian install libegl1 libegl-mesa0 libgl1-mesa-dri (scripts/setup.sh does as root)"
                )
            })?;
        Ok(Self { renderer })
    }

    /// Render the environment's current state; returns RGB rows top to bottom.
    pub(crate) fn frame(&mut self, env: &mut Go1Env) -> anyhow::Result<&[u8]> {
        self.renderer.camera_mut().lookat = env.base_position();
        self.renderer
            .sync_data(env.mj_data_mut())
            .and_then(|_| self.renderer.render())
            .map_err(|e| anyhow::anyhow!("rendering failed: {e}"))?;
        self.renderer
            .rgb_flat()
            .ok_or_else(|| anyhow::anyhow!("rendering produced no RGB image"))
    }
}

/// Where frames go.
pub(crate) trait FrameSink {
    fn push(&mut self, rgb: &[u8]) -> anyhow::Result<()>;
    /// Finish the file; returns the frames written.
    fn finish(self: Box<Self>) -> anyhow::Result<usize>;
}

/// H.264 in an MP4 container.
pub(crate) struct Mp4Sink {
    path: PathBuf,
    width: u32,
    height: u32,
    encoder: openh264::encoder::Encoder,
    writer: Option<mp4::Mp4Writer<BufWriter<File>>>,
    /// Track time units per frame (timescale = fps × 1000 / 1000 · frame duration).
    frame_ticks: u32,
    timescale: u32,
    frames: usize,
    annexb: Vec<u8>,
}

/// Split an Annex B byte stream into NAL units (without start codes).
pub(crate) fn nal_units(stream: &[u8]) -> Vec<&[u8]> {
    let mut starts = Vec::new();
    let mut i = 0;
    while i + 3 <= stream.len() {
        if stream[i] == 0 && stream[i + 1] == 0 && stream[i + 2] == 1 {
            starts.push(i + 3);
            i += 3;
        } else {
            i += 1;
        }
    }
    let mut out = Vec::new();
    for (k, &s) in starts.iter().enumerate() {
        let mut e = starts.get(k + 1).map_or(stream.len(), |&n| n - 3);
        // a 4-byte start code leaves one more zero before the next unit
        while e > s && stream[e - 1] == 0 && k + 1 < starts.len() {
            e -= 1;
        }
        out.push(&stream[s..e]);
    }
    out
}

impl Mp4Sink {
    pub(crate) fn create(path: &Path, width: u32, height: u32, fps: f64) -> anyhow::Result<Self> {
        use openh264::encoder::{
            BitRate, Complexity, EncoderConfig, FrameRate, RateControlMode, UsageType,
        };
        let cfg = EncoderConfig::new()
            .skip_frames(false)
            .usage_type(UsageType::CameraVideoRealTime)
            .rate_control_mode(RateControlMode::Bitrate)
            .bitrate(BitRate::from_bps(2_000_000))
            .max_frame_rate(FrameRate::from_hz(fps as f32))
            .complexity(Complexity::Medium);
        let encoder =
            openh264::encoder::Encoder::with_api_config(openh264::OpenH264API::from_source(), cfg)
                .map_err(|e| anyhow::anyhow!("H.264 encoder: {e}"))?;
        let file = File::create(path).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
        let timescale = (fps * 1000.0).round() as u32;
        let writer = mp4::Mp4Writer::write_start(
            BufWriter::new(file),
            &mp4::Mp4Config {
                major_brand: "isom".parse().expect("fourcc"),
                minor_version: 512,
                compatible_brands: ["isom", "iso2", "avc1", "mp41"]
                    .iter()
                    .map(|b| b.parse().expect("fourcc"))
                    .collect(),
                timescale,
            },
        )
        .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
        Ok(Self {
            path: path.to_path_buf(),
            width,
            height,
            encoder,
            writer: Some(writer),
            frame_ticks: 1000,
            timescale,
            frames: 0,
            annexb: Vec::new(),
        })
    }
}

impl FrameSink for Mp4Sink {
    fn push(&mut self, rgb: &[u8]) -> anyhow::Result<()> {
        use openh264::formats::{RgbSliceU8, YUVBuffer};
        let (w, h) = (self.width as usize, self.height as usize);
        let yuv = YUVBuffer::from_rgb8_source(RgbSliceU8::new(rgb, (w, h)));
        let bs = self
            .encoder
            .encode(&yuv)
            .map_err(|e| anyhow::anyhow!("H.264 encoder: {e}"))?;
        self.annexb.clear();
        bs.write_vec(&mut self.annexb);
        let err = |e: mp4::Error| anyhow::anyhow!("{}: {e}", self.path.display());
        let mut sample = Vec::new();
        let (mut sps, mut pps) = (None, None);
        let mut idr = false;
        for nal in nal_units(&self.annexb) {
            match nal.first().map(|b| b & 0x1f) {
                Some(7) => sps = Some(nal.to_vec()),
                Some(8) => pps = Some(nal.to_vec()),
                Some(t) => {
                    idr |= t == 5;
                    sample.extend_from_slice(&(nal.len() as u32).to_be_bytes());
                    sample.extend_from_slice(nal);
                }
                None => {}
            }
        }
        if self.frames == 0 {
            let (Some(sps), Some(pps)) = (sps, pps) else {
                return Err(anyhow::anyhow!(
                    "H.264 encoder: the first frame carries no SPS/PPS"
                ));
            };
            let writer = self.writer.as_mut().expect("open until finish");
            writer
                .add_track(&mp4::TrackConfig {
                    track_type: mp4::TrackType::Video,
                    timescale: self.timescale,
                    language: "und".into(),
                    media_conf: mp4::MediaConfig::AvcConfig(mp4::AvcConfig {
                        width: self.width as u16,
                        height: self.height as u16,
                        seq_param_set: sps,
                        pic_param_set: pps,
                    }),
                })
                .map_err(err)?;
        }
        if sample.is_empty() {
            return Err(anyhow::anyhow!(
                "H.264 encoder: frame {} produced no picture",
                self.frames
            ));
        }
        let start = self.frames as u64 * self.frame_ticks as u64;
        let writer = self.writer.as_mut().expect("open until finish");
        writer
            .write_sample(
                1,
                &mp4::Mp4Sample {
                    start_time: start,
                    duration: self.frame_ticks,
                    rendering_offset: 0,
                    is_sync: idr,
                    bytes: sample.into(),
                },
            )
            .map_err(err)?;
        self.frames += 1;
        Ok(())
    }

    fn finish(mut self: Box<Self>) -> anyhow::Result<usize> {
        let mut writer = self.writer.take().expect("open until finish");
        writer
            .write_end()
            .map_err(|e| anyhow::anyhow!("{}: {e}", self.path.display()))?;
        writer
            .into_writer()
            .flush()
            .map_err(|e| anyhow::anyhow!("{}: {e}", self.path.display()))?;
        Ok(self.frames)
    }
}

/// An animated GIF, looping.
pub(crate) struct GifSink {
    path: PathBuf,
    width: u16,
    height: u16,
    /// Frame delay in hundredths of a second.
    delay: u16,
    encoder: Option<gif::Encoder<BufWriter<File>>>,
    frames: usize,
}

impl GifSink {
    pub(crate) fn create(path: &Path, width: u32, height: u32, fps: f64) -> anyhow::Result<Self> {
        let err = |e: &dyn std::fmt::Display| anyhow::anyhow!("{}: {e}", path.display());
        let file = File::create(path).map_err(|e| err(&e))?;
        let (w, h) = (width as u16, height as u16);
        let mut encoder =
            gif::Encoder::new(BufWriter::new(file), w, h, &[]).map_err(|e| err(&e))?;
        encoder
            .set_repeat(gif::Repeat::Infinite)
            .map_err(|e| err(&e))?;
        Ok(Self {
            path: path.to_path_buf(),
            width: w,
            height: h,
            delay: (100.0 / fps).round() as u16,
            encoder: Some(encoder),
            frames: 0,
        })
    }
}

impl FrameSink for GifSink {
    fn push(&mut self, rgb: &[u8]) -> anyhow::Result<()> {
        let mut frame = gif::Frame::from_rgb_speed(self.width, self.height, rgb, 10);
        frame.delay = self.delay;
        self.encoder
            .as_mut()
            .expect("open until finish")
            .write_frame(&frame)
            .map_err(|e| anyhow::anyhow!("{}: {e}", self.path.display()))?;
        self.frames += 1;
        Ok(())
    }

    fn finish(mut self: Box<Self>) -> anyhow::Result<usize> {
        let enc = self.encoder.take().expect("open until finish");
        enc.into_inner()
            .map_err(|e| anyhow::anyhow!("{}: {e}", self.path.display()))?
            .flush()
            .map_err(|e| anyhow::anyhow!("{}: {e}", self.path.display()))?;
        Ok(self.frames)
    }
}

/// Open the sink for `path`'s format.
pub(crate) fn sink(
    path: &Path,
    width: u32,
    height: u32,
    fps: f64,
) -> anyhow::Result<Box<dyn FrameSink>> {
    if let Some(dir) = path.parent()
        && !dir.as_os_str().is_empty()
    {
        std::fs::create_dir_all(dir).map_err(|e| anyhow::anyhow!("{}: {e}", dir.display()))?;
    }
    Ok(match Format::of(path)? {
        Format::Mp4 => Box::new(Mp4Sink::create(path, width, height, fps)?),
        Format::Gif => Box::new(GifSink::create(path, width, height, fps)?),
    })
}

/// Control steps between frames for `fps` (must divide the control rate).
pub(crate) fn frame_stride(cfg: &Config, fps: Option<f64>) -> anyhow::Result<(usize, f64)> {
    let rate = 1.0 / cfg.control_dt();
    let Some(fps) = fps else {
        return Ok((1, rate));
    };
    let k = rate / fps;
    if !(fps.is_finite() && fps > 0.0) || (k - k.round()).abs() > 1e-9 || k.round() < 1.0 {
        return Err(anyhow::anyhow!(
            "--fps {fps}: must divide the control rate of {rate} Hz (e.g. {rate}, {}, {})",
            rate / 2.0,
            rate / 4.0
        ));
    }
    Ok((k.round() as usize, fps))
}

#[derive(Debug, clap::Args)]
pub struct RenderArgs {
    /// Training checkpoint; its config is used.
    #[arg(long)]
    checkpoint: Option<PathBuf>,
    /// Output file, FILE.mp4 or FILE.gif.
    #[arg(long)]
    out: PathBuf,
    /// Seconds of simulated time (the video is shorter if the robot falls).
    #[arg(long, default_value_t = 10.0)]
    seconds: f64,
    #[arg(long, default_value_t = 640)]
    width: u32,
    #[arg(long, default_value_t = 360)]
    height: u32,
    /// Frames per second (default: the control rate; must divide it).
    #[arg(long)]
    fps: Option<f64>,
    /// Environment seed of the episode.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Render the prior alone (Δa = 0): with --config, or with a checkpoint's config.
    #[arg(long)]
    prior_only: bool,
    /// Experiment config (TOML), with --prior-only.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Push the trunk with this force (N), as `actor eval --push-newtons`.
    #[arg(long)]
    push_newtons: Option<f64>,
    /// With a commanded config ([command]): follow this command, "vx,vy,wz" (m/s, m/s,
    /// rad/s), for the whole episode.
    #[arg(long, allow_hyphen_values = true, conflicts_with = "command_schedule")]
    command: Option<String>,
    /// With a commanded config: a schedule "T:vx,vy,wz;T:vx,vy,wz;..." of commands, each
    /// followed from its start time T (s; the first from 0 whatever its T).
    #[arg(long, allow_hyphen_values = true)]
    command_schedule: Option<String>,
    /// Walk on rough ground of this roughness (cm), as `actor robustness`'s terrain rows:
    /// the rough scene beside the config's flat one, every grid point uniform in [0, CM].
    #[arg(long)]
    terrain_cm: Option<f64>,
}

/// `actor render`: renders the episode and prints its `RenderReport` as JSON.
pub fn run(args: &RenderArgs) -> anyhow::Result<()> {
    let (mut cfg, policy) = resolve(
        args.checkpoint.as_deref(),
        args.config.as_deref(),
        args.prior_only,
    )?;
    if let Some(cm) = args.terrain_cm {
        if !(cm.is_finite() && cm >= 0.0) {
            anyhow::bail!("--terrain-cm must be finite and >= 0, got {cm}");
        }
        cfg = Perturbation::TerrainCm(cm).apply(&cfg)?;
    }
    let commands = match (&args.command, &args.command_schedule) {
        (Some(c), _) => vec![(
            0.0,
            Command::parse(c).map_err(|e| anyhow::anyhow!("--command: {e}"))?,
        )],
        (None, Some(s)) => parse_schedule(s)?,
        (None, None) => Vec::new(),
    };
    let opts = RenderOptions {
        commands,
        out: args.out.clone(),
        seconds: args.seconds,
        width: args.width,
        height: args.height,
        seed: args.seed,
        fps: args.fps,
        push_newtons: args.push_newtons,
    };
    let report = render(&cfg, policy.as_ref(), &opts)?;
    println!("{}", serde_json::to_string(&report)?);
    Ok(())
}

/// Render one episode of `policy` (or of the prior alone, with `None`) to `opts.out`.
pub(crate) fn render(
    cfg: &Config,
    policy: Option<&TrainedPolicy>,
    opts: &RenderOptions,
) -> anyhow::Result<RenderReport> {
    if !(opts.seconds.is_finite() && opts.seconds > 0.0) {
        return Err(anyhow::anyhow!(
            "--seconds must be positive, got {}",
            opts.seconds
        ));
    }
    if let Some(f) = opts.push_newtons
        && !(f.is_finite() && f >= 0.0)
    {
        return Err(anyhow::anyhow!(
            "--push-newtons must be finite and >= 0, got {f}"
        ));
    }
    let format = Format::of(&opts.out)?;
    let (stride, fps) = frame_stride(cfg, opts.fps)?;
    let t0 = std::time::Instant::now();
    let mut env = Go1Env::new(cfg, opts.seed)?;
    let mut camera = Camera::new(&mut env, opts.width, opts.height)?;
    let steps_total = ((opts.seconds / cfg.control_dt()).round() as usize).max(1);
    let pushes = opts.push_newtons.map_or_else(Vec::new, |f| {
        push_schedule(
            opts.seed,
            cfg.sim.episode_steps,
            cfg.control_dt(),
            f,
            PushDirection::Random,
        )
    });
    let mut ctrl = EvalController::new(cfg, policy, false, opts.seed).with_pushes(pushes);
    let mut out = sink(&opts.out, opts.width, opts.height, fps)?;
    let mut delta = vec![0.0; cfg.act_dim()];
    if !opts.commands.is_empty() && cfg.command.is_none() {
        return Err(anyhow::anyhow!(
            "--command needs a commanded config (a [command] section), e.g. configs/residual_trpo_commanded.toml"
        ));
    }
    let mut schedule = opts.commands.iter().peekable();
    if let Some((_, c)) = schedule.next() {
        env.set_fixed_command(Some(*c));
    }
    let mut obs = env.reset().to_vec();
    out.push(camera.frame(&mut env)?)?;
    let (mut steps, mut fell) = (0, false);
    while steps < steps_total {
        if let Some((_, c)) = schedule.next_if(|(t, _)| *t <= steps as f64 * cfg.control_dt()) {
            env.set_fixed_command(Some(*c));
            obs.copy_from_slice(env.obs());
        }
        ctrl.before_step(&mut env, &obs);
        ctrl.act(&obs, &mut delta);
        let o = env.step(&delta);
        steps += 1;
        obs.copy_from_slice(env.obs());
        if steps % stride == 0 {
            out.push(camera.frame(&mut env)?)?;
        }
        if o.done() {
            fell = o.terminated;
            break;
        }
    }
    let frames = out.finish()?;
    let bytes = std::fs::metadata(&opts.out)
        .map(|m| m.len())
        .map_err(|e| anyhow::anyhow!("{}: {e}", opts.out.display()))?;
    Ok(RenderReport {
        out: opts.out.clone(),
        format: match format {
            Format::Mp4 => "mp4",
            Format::Gif => "gif",
        },
        frames,
        fps,
        width: opts.width,
        height: opts.height,
        bytes,
        steps,
        fell,
        render_seconds: t0.elapsed().as_secs_f64(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn command_schedules_parse_and_bad_ones_are_refused() {
        let s = parse_schedule("0:0.5,0,0; 5:0,0.2,-1").unwrap();
        assert_eq!(
            s,
            vec![
                (0.0, Command::new(0.5, 0.0, 0.0)),
                (5.0, Command::new(0.0, 0.2, -1.0))
            ]
        );
        for bad in ["", "0.5,0,0", "3:0,0,0;2:0,0,0", "x:0,0,0", "0:1,2"] {
            assert!(parse_schedule(bad).is_err(), "{bad}");
        }
    }

    fn cfg() -> Config {
        Config::load(&common::config::workspace_root().join("configs/residual_trpo.toml")).unwrap()
    }

    fn temp(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("go1trpo-render-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        d.join(name)
    }

    /// Mean (r, g, b) of the pixels in the box [x0, x1) × [y0, y1) given as fractions.
    fn mean_rgb(rgb: &[u8], w: usize, h: usize, x: (f64, f64), y: (f64, f64)) -> [f64; 3] {
        let (x0, x1) = ((x.0 * w as f64) as usize, (x.1 * w as f64) as usize);
        let (y0, y1) = ((y.0 * h as f64) as usize, (y.1 * h as f64) as usize);
        let mut s = [0.0; 3];
        for r in y0..y1 {
            for c in x0..x1 {
                for k in 0..3 {
                    s[k] += rgb[(r * w + c) * 3 + k] as f64;
                }
            }
        }
        let n = ((x1 - x0) * (y1 - y0)) as f64;
        s.map(|v| v / n)
    }

    #[test]
    fn a_frame_shows_the_orange_trunk_at_the_centre_against_the_blue_floor() {
        let cfg = cfg();
        let mut env = Go1Env::new(&cfg, 0).unwrap();
        let (w, h) = (320, 180);
        let mut cam = Camera::new(&mut env, w, h).unwrap();
        let rgb = cam.frame(&mut env).unwrap().to_vec();
        let (w, h) = (w as usize, h as usize);
        assert_eq!(rgb.len(), w * h * 3);
        // not blank: the pixel values spread
        let mean = rgb.iter().map(|&v| v as f64).sum::<f64>() / rgb.len() as f64;
        let var = rgb.iter().map(|&v| (v as f64 - mean).powi(2)).sum::<f64>() / rgb.len() as f64;
        assert!(
            var.sqrt() > 20.0,
            "flat image: mean {mean}, std {}",
            var.sqrt()
        );
        // the trunk (rgba 0.75 0.45 0.1) projects to the centre; the floor (blue checker)
        // fills the bottom corners
        let trunk = mean_rgb(&rgb, w, h, (0.46, 0.54), (0.46, 0.54));
        let floor = mean_rgb(&rgb, w, h, (0.0, 0.1), (0.9, 1.0));
        assert!(trunk[0] > trunk[2] + 60.0, "trunk region {trunk:?}");
        assert!(floor[2] > floor[0] + 15.0, "floor region {floor:?}");
        // and a frame is not the same after the robot moved
        env.step(&[0.0; 12]);
        let mut moved = env.base_position();
        moved[0] += 0.3;
        let mut qpos = env.mj_data_mut().qpos().to_vec();
        qpos[..3].copy_from_slice(&moved);
        let qvel = env.mj_data_mut().qvel().to_vec();
        env.set_state(&qpos, &qvel);
        let rgb2 = cam.frame(&mut env).unwrap();
        let diff = rgb.iter().zip(rgb2).filter(|(a, b)| a != b).count();
        assert!(diff > w * h / 20, "{diff} pixels changed");
    }

    #[test]
    fn too_large_or_odd_frames_are_refused() {
        let cfg = cfg();
        let mut env = Go1Env::new(&cfg, 0).unwrap();
        let e = Camera::new(&mut env, 2000, 720).err().unwrap().to_string();
        assert!(e.contains("scene.xml") && e.contains("offwidth"), "{e}");
        assert!(
            Camera::new(&mut env, 321, 180)
                .err()
                .unwrap()
                .to_string()
                .contains("even")
        );
        assert!(
            Format::of(Path::new("a.avi"))
                .unwrap_err()
                .to_string()
                .contains("a.avi")
        );
        assert!(frame_stride(&cfg, Some(7.0)).is_err());
        assert_eq!(frame_stride(&cfg, Some(10.0)).unwrap(), (2, 10.0));
    }

    /// A rendered prior episode of 0.25 s: 1 + 5 frames in each format, parsed back.
    #[test]
    fn mp4_and_gif_of_an_episode_parse_back_with_their_frames_and_size() {
        let cfg = cfg();
        let (w, h) = (96u32, 64u32);
        for name in ["clip.mp4", "clip.gif"] {
            let out = temp(name);
            let r = render(
                &cfg,
                None,
                &RenderOptions {
                    out: out.clone(),
                    seconds: 0.25,
                    width: w,
                    height: h,
                    seed: 3,
                    fps: None,
                    push_newtons: None,
                    commands: Vec::new(),
                },
            )
            .unwrap();
            assert_eq!((r.frames, r.steps), (6, 5), "{name}");
            let bytes = std::fs::read(&out).unwrap();
            assert_eq!(r.bytes, bytes.len() as u64);
            if name.ends_with(".mp4") {
                let size = bytes.len() as u64;
                let mut mp4 =
                    mp4::Mp4Reader::read_header(std::io::Cursor::new(bytes), size).unwrap();
                assert_eq!(mp4.tracks().len(), 1);
                let (&id, track) = mp4.tracks().iter().next().unwrap();
                assert_eq!((track.width() as u32, track.height() as u32), (w, h));
                assert_eq!(track.sample_count(), 6);
                assert!(
                    (track.frame_rate() - 20.0).abs() < 1e-6,
                    "{}",
                    track.frame_rate()
                );
                // decode every sample back to a picture of the right size
                let mut annexb = Vec::new();
                for ps in [
                    track.sequence_parameter_set().unwrap(),
                    track.picture_parameter_set().unwrap(),
                ] {
                    annexb.extend_from_slice(&[0, 0, 0, 1]);
                    annexb.extend_from_slice(ps);
                }
                let mut dec = openh264::decoder::Decoder::new().unwrap();
                let mut pictures = 0;
                for i in 1..=6 {
                    let s = mp4.read_sample(id, i).unwrap().unwrap();
                    let mut b = &s.bytes[..];
                    while b.len() >= 4 {
                        let n = u32::from_be_bytes(b[..4].try_into().unwrap()) as usize;
                        annexb.extend_from_slice(&[0, 0, 0, 1]);
                        annexb.extend_from_slice(&b[4..4 + n]);
                        b = &b[4 + n..];
                    }
                    if let Some(pic) = dec.decode(&annexb).unwrap() {
                        let mut rgb = vec![0; (w * h * 3) as usize];
                        pic.write_rgb8(&mut rgb);
                        assert!(rgb.iter().any(|&v| v > 0));
                        pictures += 1;
                    }
                    annexb.clear();
                }
                pictures += dec.flush_remaining().unwrap().len();
                assert_eq!(pictures, 6);
            } else {
                let mut opts = gif::DecodeOptions::new();
                opts.set_color_output(gif::ColorOutput::RGBA);
                let mut dec = opts.read_info(std::io::Cursor::new(bytes)).unwrap();
                assert_eq!((dec.width() as u32, dec.height() as u32), (w, h));
                let mut frames = 0;
                while let Some(f) = dec.read_next_frame().unwrap() {
                    assert_eq!((f.width as u32, f.height as u32), (w, h));
                    assert_eq!(f.delay, 5, "1/20 s in hundredths");
                    frames += 1;
                }
                assert_eq!(frames, 6);
            }
            std::fs::remove_file(out).ok();
        }
    }
}
