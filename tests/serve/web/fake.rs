//! A stand-in for the daemon behind the HTTP side: the T3R3's real kinematics, a pose the test
//! sets, a status and events the test writes; frames tick with the wall clock at 1 kHz.

use std::io::{Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use vmp::config::Platform;
use vmp::kinematics::{Kinematics, Pose};
use vmp::telemetry::{Exposition, Frame, Health, LiveEvent, LiveSource, Scene, Status};
use vmp::web::http::{self, Content, HttpConfig, HttpServer};

pub fn platform(name: &str) -> Platform {
    let p = format!("{}/config/{name}", env!("CARGO_MANIFEST_DIR"));
    vmp::config::load(std::path::Path::new(&p)).expect("shipped config")
}

#[derive(Default)]
pub struct FakeState {
    pub pose: Pose,
    pub flags: Vec<u8>,
    pub status: Status,
    pub events: Vec<LiveEvent>,
    pub health: Option<String>,
    /// Extra bytes in every frame (to fill a slow client's buffers sooner).
    pub padding: usize,
}

pub struct Fake {
    scene: Scene,
    kin: Kinematics,
    start: Instant,
    pub state: Mutex<FakeState>,
}

impl Fake {
    pub fn new(platform: &Platform) -> Arc<Fake> {
        let n = platform.actuator_count();
        let status = Status {
            dialect: "vmp".into(),
            state: "parked".into(),
            ..Status::default()
        };
        Arc::new(Fake {
            scene: Scene::new(platform, "live", "vmp"),
            kin: platform.kinematics.clone(),
            start: Instant::now(),
            state: Mutex::new(FakeState {
                flags: vec![0; n],
                status,
                ..FakeState::default()
            }),
        })
    }

    pub fn set(&self, f: impl FnOnce(&mut FakeState)) {
        f(&mut self.state.lock().expect("fake state"));
    }

    pub fn event(&self, kind: &'static str, name: &str, detail: &str) {
        let t = self.start.elapsed().as_secs_f64();
        self.set(|s| {
            let seq = s.events.len() as u64 + 1;
            s.events.push(LiveEvent {
                seq,
                t,
                kind,
                name: name.into(),
                detail: detail.into(),
            });
        });
    }

    /// Serve it on 127.0.0.1:0.
    pub fn serve(self: &Arc<Fake>, config: HttpConfig) -> HttpServer {
        let l = http::bind("127.0.0.1:0".parse().expect("addr")).expect("bind");
        HttpServer::start(l, Content::Live(self.clone()), config).expect("start")
    }
}

impl LiveSource for Fake {
    fn scene(&self) -> &Scene {
        &self.scene
    }
    fn frame(&self) -> Option<Frame> {
        let el = self.start.elapsed();
        let s = self.state.lock().expect("fake state");
        let theta = self
            .kin
            .inverse(&s.pose)
            .unwrap_or_else(|_| vec![0.0; s.flags.len()]);
        let t = el.as_secs_f64();
        let mut effort: Vec<f64> = (0..theta.len())
            .map(|i| 120.0 * (t * 2.0 + i as f64).sin())
            .collect();
        effort.extend(std::iter::repeat_n(0.0, s.padding));
        Some(Frame {
            tick: el.as_millis() as u64,
            t,
            theta: theta.clone(),
            measured: theta.clone(),
            target: theta,
            effort,
            speed: vec![0.0; s.flags.len()],
            flags: s.flags.clone(),
            pose: s.pose,
            specific_force: [0.1 * t.sin(), 0.0, 9.81],
            angular_velocity: [0.0, 0.05 * t.cos(), 0.0],
        })
    }
    fn status(&self) -> Status {
        self.state.lock().expect("fake state").status.clone()
    }
    fn events_after(&self, after: u64, max: usize) -> Vec<LiveEvent> {
        let s = self.state.lock().expect("fake state");
        let new: Vec<_> = s.events.iter().filter(|e| e.seq > after).cloned().collect();
        new[new.len().saturating_sub(max)..].to_vec()
    }
    fn metrics(&self, out: &mut Exposition) {
        out.single(
            "vmp_fake_ticks_total",
            "Ticks of the fake.",
            vmp::telemetry::metrics::Kind::Counter,
            self.start.elapsed().as_millis() as f64,
        );
    }
    fn health(&self) -> Health {
        match &self.state.lock().expect("fake state").health {
            None => Health::Ok,
            Some(why) => Health::Unavailable(why.clone()),
        }
    }
}

/// A response read off the wire.
pub struct Reply {
    pub status: u16,
    pub head: String,
    pub body: String,
}

/// Send raw bytes, read the whole response (the server closes).
pub fn raw(addr: SocketAddr, request: &[u8]) -> Reply {
    let mut s = TcpStream::connect(addr).expect("connect");
    s.set_read_timeout(Some(Duration::from_secs(10)))
        .expect("timeout");
    s.write_all(request).expect("send");
    let mut buf = Vec::new();
    let _ = s.read_to_end(&mut buf);
    parse_reply(&buf)
}

pub fn parse_reply(buf: &[u8]) -> Reply {
    let text = String::from_utf8_lossy(buf).into_owned();
    let (head, body) = text.split_once("\r\n\r\n").unwrap_or((&text, ""));
    let status = head
        .split(' ')
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(0);
    Reply {
        status,
        head: head.to_string(),
        body: body.to_string(),
    }
}

pub fn get(addr: SocketAddr, path: &str) -> Reply {
    raw(
        addr,
        format!("GET {path} HTTP/1.1\r\nHost: localhost\r\n\r\n").as_bytes(),
    )
}
