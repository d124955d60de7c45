//! The iceoryx2 sink: every reconstruction written in place into a shared-memory sample of the
//! `evox/voxels` service ([`VoxelFrame32`]) and sent; subscribers read it without a copy. A full
//! subscriber buffer drops its oldest sample (safe overflow), so the node never waits.

use crate::publish::{Sink, SinkError};
use crate::payload::Reconstruction;
use crate::shm::{EventPacketHeader, EventService, ShmError, Svc, VOXELS, VoxelFrame32, VoxelService, event_service, node, qos, voxel_service};
use iceoryx2::port::publisher::Publisher;
use iceoryx2::sample_mut_uninit::SampleMutUninit;
use iceoryx2::prelude::*;

type VoxelLoan = SampleMutUninit<Svc, std::mem::MaybeUninit<VoxelFrame32>, ()>;

pub struct ShmSink {
    voxels: GridPublisher,
    /// The fused grids' service, when there is one.
    fused: Option<GridPublisher>,
    /// One node for both services (declared last: dropped after their ports).
    _node: Node<Svc>,
}

/// One service's publisher of [`VoxelFrame32`]s.
struct GridPublisher {
    /// The sample the next grid goes into, loaned and its pages touched after the previous send
    /// (declared first: it goes back before the publisher is dropped).
    next: Option<VoxelLoan>,
    publisher: Publisher<Svc, VoxelFrame32, ()>,
    _service: VoxelService,
    service: String,
}

impl ShmSink {
    /// A publisher on `service`, and one on `fused` for the fused grids, of one iceoryx2 node.
    pub fn new(service: &str, fused: Option<&str>) -> crate::shm::Result<Self> {
        let node = node("evox")?;
        let voxels = GridPublisher::new(&node, service)?;
        let fused = fused.map(|f| GridPublisher::new(&node, f)).transpose()?;
        Ok(Self { voxels, fused, _node: node })
    }
}

impl GridPublisher {
    fn new(node: &Node<Svc>, service: &str) -> crate::shm::Result<Self> {
        let svc = voxel_service(node, service)?;
        let publisher = svc.publisher_builder().max_loaned_samples(2).create().map_err(|source| ShmError::Publisher { service: service.into(), source })?;
        let mut p = Self { next: None, publisher, _service: svc, service: service.into() };
        p.next = Some(p.loan()?);
        Ok(p)
    }

    /// A sample with every page touched. Why: a loan took about 17 µs of a 50 µs hop here, and the
    /// slowest hops were the ones whose sample had to be found or faulted in; done after a send,
    /// that work is off the path from scan complete to the subscriber.
    fn loan(&self) -> crate::shm::Result<VoxelLoan> {
        let mut sample = self.publisher.loan_uninit().map_err(|source| ShmError::Loan { service: self.service.clone(), source })?;
        // SAFETY: the payload is size_of::<VoxelFrame32>() writable bytes; zeros are a valid frame.
        unsafe { std::ptr::write_bytes(sample.payload_mut().as_mut_ptr().cast::<u8>(), 0, size_of::<VoxelFrame32>()) };
        Ok(sample)
    }

    fn send(&mut self, r: &Reconstruction) -> Result<(), SinkError> {
        if r.occupancy.len() != VOXELS || r.probability.len() != VOXELS {
            return Err(ShmError::NotAGrid { service: self.service.clone(), scan: r.scan_seq }.into());
        }
        let mut sample = match self.next.take() {
            Some(sample) => sample,
            None => self.loan()?,
        };
        let p: *mut VoxelFrame32 = sample.payload_mut().as_mut_ptr();
        // SAFETY: every field is plain numbers, so writing each one through raw pointers leaves the
        // whole struct initialised (no padding: see the layout asserts in `shm`).
        let sample = unsafe {
            (&raw mut (*p).seq).write(r.scan_seq);
            (&raw mut (*p).scan_start_ns).write(r.start_ns);
            (&raw mut (*p).scan_end_ns).write(r.end_ns);
            (&raw mut (*p).size).write([32; 3]);
            (&raw mut (*p).threshold).write(r.threshold);
            (&raw mut (*p).crop).write([r.crop.x, r.crop.y, r.crop.width as i32, r.crop.height as i32]);
            std::ptr::copy_nonoverlapping(r.occupancy.as_ptr(), (&raw mut (*p).occupancy).cast::<u8>(), VOXELS);
            std::ptr::copy_nonoverlapping(r.probability.as_ptr(), (&raw mut (*p).probability).cast::<f32>(), VOXELS);
            sample.assume_init()
        };
        sample.send().map_err(|source| ShmError::Send { service: self.service.clone(), source })?;
        // A failed loan here is not a lost grid: the next call loans again and reports its error.
        self.next = self.loan().ok();
        Ok(())
    }
}

impl Sink for ShmSink {
    fn voxels(&mut self, r: &Reconstruction) -> Result<(), SinkError> {
        self.voxels.send(r)
    }
    fn fused(&mut self, r: &Reconstruction) -> Result<(), SinkError> {
        match &mut self.fused {
            Some(f) => f.send(r),
            None => Ok(()),
        }
    }
    fn finish(&mut self) -> Result<(), SinkError> {
        Ok(())
    }
}

/// Publishes event packets on `evox/events` (`evox replay --to shm`; what a driver process does).
pub struct ShmPacketSink {
    publisher: Publisher<Svc, [u8], EventPacketHeader>,
    service: String,
    _service: EventService,
    _node: Node<Svc>,
}

impl ShmPacketSink {
    pub fn new(service: &str) -> crate::shm::Result<Self> {
        let node = node("evox_replay")?;
        let svc = event_service(&node, service)?;
        let publisher = svc
            .publisher_builder()
            .initial_max_slice_len(qos::EV_INITIAL_MAX_SLICE)
            .allocation_strategy(AllocationStrategy::PowerOfTwo)
            .create()
            .map_err(|source| ShmError::Publisher { service: service.into(), source })?;
        Ok(Self { publisher, service: service.into(), _service: svc, _node: node })
    }
}

impl crate::publish::PacketSink for ShmPacketSink {
    fn packet(&mut self, p: &crate::payload::SourcePacket) -> Result<(), SinkError> {
        let encoding = EventPacketHeader::encoding_code(&p.encoding).ok_or_else(|| ShmError::Encoding { service: self.service.clone(), encoding: p.encoding.clone() })?;
        let header = EventPacketHeader { encoding, width: p.width, height: p.height, flags: u32::from(p.big_endian), time_base: p.time_base_ns, seq: p.seq };
        let mut sample = self.publisher.loan_slice_uninit(p.payload.len()).map_err(|source| ShmError::Loan { service: self.service.clone(), source })?;
        *sample.user_header_mut() = header;
        sample.write_from_slice(&p.payload).send().map_err(|source| ShmError::Send { service: self.service.clone(), source })?;
        Ok(())
    }
}
