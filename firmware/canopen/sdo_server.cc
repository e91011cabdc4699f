#include "canopen/sdo_server.h"

#include <algorithm>
#include <cstring>

namespace fg::canopen {
namespace {

// Command specifiers (byte 0, bits 7..5).
constexpr std::uint8_t kCcsDownloadSegment = 0;
constexpr std::uint8_t kCcsInitiateDownload = 1;
constexpr std::uint8_t kCcsInitiateUpload = 2;
constexpr std::uint8_t kCcsUploadSegment = 3;
constexpr std::uint8_t kCcsAbort = 4;
constexpr std::uint8_t kScsUploadSegment = 0x00;
constexpr std::uint8_t kScsDownloadSegment = 0x20;
constexpr std::uint8_t kScsInitiateUpload = 0x40;
constexpr std::uint8_t kScsInitiateDownload = 0x60;
constexpr std::uint8_t kScsAbort = 0x80;
constexpr std::uint8_t kToggle = 0x10;

std::uint32_t le32(const std::uint8_t* p) {
  return std::uint32_t{p[0]} | std::uint32_t{p[1]} << 8 | std::uint32_t{p[2]} << 16 |
         std::uint32_t{p[3]} << 24;
}

}  // namespace

void SdoServer::on_request(const bus::CanFrame& f, core::TimeUs now_us) {
  counters_.requests.inc();
  if (state_ == State::kWriting) {  // one write at a time; a client's abort needs no answer
    if (f.len == 8 && f.data[0] >> 5 == kCcsAbort) {
      // The client stopped waiting (its timeout is shorter than the write): the write still
      // completes, but its answer would be taken for the client's next request. 2F00h counts
      // the outcome.
      client_gone_ = true;
      counters_.aborts_taken.inc();
      return;
    }
    bus::CanFrame r = make_frame(kSdoTxBase + node_id_, 8);
    r.data[0] = kScsAbort;
    r.data[1] = f.data[1];
    r.data[2] = f.data[2];
    r.data[3] = f.data[3];
    for (unsigned k = 0; k < 4; ++k) {
      r.data[4 + k] = static_cast<std::uint8_t>(abort_code::kDeviceState >> (8 * k));
    }
    counters_.aborts_sent.inc();
    if (!port_.send(r)) counters_.tx_failed.inc();
    return;
  }
  if (f.len != 8) {  // CiA 301: every SDO frame has 8 bytes
    index_ = 0;
    sub_ = 0;
    return abort(abort_code::kInvalidCommand);
  }
  last_us_ = now_us;
  const std::uint8_t ccs = f.data[0] >> 5;
  switch (ccs) {
    case kCcsInitiateDownload: return initiate_download(f);
    case kCcsInitiateUpload: return initiate_upload(f);
    case kCcsDownloadSegment:
      if (state_ == State::kDownloading) return download_segment(f);
      break;
    case kCcsUploadSegment:
      if (state_ == State::kUploading) return upload_segment(f);
      break;
    case kCcsAbort:
      if (state_ != State::kIdle) counters_.aborts_taken.inc();
      state_ = State::kIdle;
      return;
    default: break;  // block upload / download (5, 6) and 7
  }
  if (state_ == State::kIdle) {  // a segment outside a transfer names no object
    index_ = static_cast<std::uint16_t>(f.data[1] | f.data[2] << 8);
    sub_ = f.data[3];
  }
  abort(abort_code::kInvalidCommand);
}

void SdoServer::poll(core::TimeUs now_us) {
  if (state_ == State::kWriting) {
    const std::uint32_t code = objects_.write_result();
    if (code == ObjectAccess::kWritePending) return;
    if (client_gone_) {
      state_ = State::kIdle;
      return;
    }
    if (code != 0) return abort(code);
    state_ = State::kIdle;
    return respond(response_, nullptr, 0);
  }
  if (state_ != State::kIdle && now_us - last_us_ > timeout_us_) {
    counters_.timeouts.inc();
    abort(abort_code::kTimeout);
  }
}

void SdoServer::initiate_download(const bus::CanFrame& f) {
  index_ = static_cast<std::uint16_t>(f.data[1] | f.data[2] << 8);
  sub_ = f.data[3];
  state_ = State::kIdle;  // a new initiate ends whatever the client left behind
  const bool expedited = (f.data[0] & 0x02) != 0;
  const bool sized = (f.data[0] & 0x01) != 0;
  std::size_t size = 0;
  if (expedited && sized) {
    size = 4u - ((f.data[0] >> 2) & 0x03);
  } else if (expedited) {  // size not said: the object's, at most the 4 bytes the frame holds
    const std::size_t fixed = objects_.fixed_size(index_, sub_);
    size = fixed >= 1 && fixed <= 4 ? fixed : 4u;
  } else if (sized) {
    size = le32(&f.data[4]);
    if (size > kMaxValueBytes) return abort(abort_code::kLengthTooHigh);
  }
  if (const std::uint32_t code = objects_.check_write(index_, sub_, sized || expedited ? size : 0))
    return abort(code);
  if (expedited) return finish_download(&f.data[4], size, kScsInitiateDownload);
  state_ = State::kDownloading;
  size_ = sized ? size : 0;
  offset_ = 0;
  toggle_ = 0;
  respond(kScsInitiateDownload, nullptr, 0);
}

void SdoServer::download_segment(const bus::CanFrame& f) {
  if ((f.data[0] & kToggle) != toggle_) return abort(abort_code::kToggleBit);
  const std::size_t n = 7u - ((f.data[0] >> 1) & 0x07);
  const bool last = (f.data[0] & 0x01) != 0;
  if (offset_ + n > kMaxValueBytes || (size_ != 0 && offset_ + n > size_))
    return abort(abort_code::kLengthTooHigh);
  std::memcpy(&buffer_[offset_], &f.data[1], n);
  offset_ += n;
  const std::uint8_t toggle = toggle_;
  toggle_ ^= kToggle;
  if (!last) return respond(kScsDownloadSegment | toggle, nullptr, 0);
  if (size_ != 0 && offset_ != size_) return abort(abort_code::kLengthMismatch);
  finish_download(buffer_.data(), offset_, static_cast<std::uint8_t>(kScsDownloadSegment | toggle));
}

void SdoServer::finish_download(const std::uint8_t* data, std::size_t len, std::uint8_t response) {
  const std::uint32_t code = objects_.write(index_, sub_, data, len);
  if (code == ObjectAccess::kWritePending) {
    state_ = State::kWriting;
    response_ = response;
    client_gone_ = false;
    return;
  }
  if (code != 0) return abort(code);
  state_ = State::kIdle;
  respond(response, nullptr, 0);
}

void SdoServer::initiate_upload(const bus::CanFrame& f) {
  index_ = static_cast<std::uint16_t>(f.data[1] | f.data[2] << 8);
  sub_ = f.data[3];
  state_ = State::kIdle;
  std::size_t len = 0;
  if (const std::uint32_t code = objects_.read(index_, sub_, buffer_.data(), kMaxValueBytes, len))
    return abort(code);
  if (len <= 4 && len > 0) {
    return respond(static_cast<std::uint8_t>(kScsInitiateUpload | (4u - len) << 2 | 0x03),
                   buffer_.data(), len);
  }
  const std::uint8_t size[4] = {static_cast<std::uint8_t>(len), static_cast<std::uint8_t>(len >> 8),
                                static_cast<std::uint8_t>(len >> 16),
                                static_cast<std::uint8_t>(len >> 24)};
  state_ = State::kUploading;
  size_ = len;
  offset_ = 0;
  toggle_ = 0;
  respond(kScsInitiateUpload | 0x01, size, 4);
}

void SdoServer::upload_segment(const bus::CanFrame& f) {
  if ((f.data[0] & kToggle) != toggle_) return abort(abort_code::kToggleBit);
  const std::size_t n = std::min<std::size_t>(7, size_ - offset_);
  const bool last = offset_ + n == size_;
  bus::CanFrame r = make_frame(kSdoTxBase + node_id_, 8);
  r.data[0] =
      static_cast<std::uint8_t>(kScsUploadSegment | toggle_ | (7u - n) << 1 | (last ? 0x01 : 0x00));
  std::memcpy(&r.data[1], &buffer_[offset_], n);
  offset_ += n;
  toggle_ ^= kToggle;
  if (last) state_ = State::kIdle;
  if (!port_.send(r)) counters_.tx_failed.inc();
}

void SdoServer::abort(std::uint32_t code) {
  state_ = State::kIdle;
  counters_.aborts_sent.inc();
  bus::CanFrame r = make_frame(kSdoTxBase + node_id_, 8);
  r.data[0] = kScsAbort;
  r.data[1] = static_cast<std::uint8_t>(index_);
  r.data[2] = static_cast<std::uint8_t>(index_ >> 8);
  r.data[3] = sub_;
  for (unsigned k = 0; k < 4; ++k) r.data[4 + k] = static_cast<std::uint8_t>(code >> (8 * k));
  if (!port_.send(r)) counters_.tx_failed.inc();
}

void SdoServer::respond(std::uint8_t command, const std::uint8_t* data, std::size_t len) {
  bus::CanFrame r = make_frame(kSdoTxBase + node_id_, 8);
  r.data[0] = command;
  const bool names_object =
      (command & 0xE0) == kScsInitiateDownload || (command & 0xE0) == kScsInitiateUpload;
  if (names_object) {
    r.data[1] = static_cast<std::uint8_t>(index_);
    r.data[2] = static_cast<std::uint8_t>(index_ >> 8);
    r.data[3] = sub_;
    if (len != 0) std::memcpy(&r.data[4], data, len);
  }
  if (!port_.send(r)) counters_.tx_failed.inc();
}

}  // namespace fg::canopen
