#include "canopen/sdo_server.h"

#include <gtest/gtest.h>

#include "canopen/test_objects_test_support.h"

namespace fg::canopen {
namespace {

using test::abort_of;
using test::request;

class SdoServerTest : public ::testing::Test {
 protected:
  SdoServerTest() { server.set_node_id(5); }
  /// The one response to `f`, sent at `now_us`.
  bus::CanFrame exchange(const bus::CanFrame& f, core::TimeUs now_us = 0) {
    port.clear_sent();
    server.on_request(f, now_us);
    EXPECT_EQ(port.sent_count(), 1u);
    EXPECT_EQ(port.last_sent().id, 0x585u);
    EXPECT_FALSE(port.last_sent().extended);
    EXPECT_EQ(port.last_sent().len, 8);
    return port.last_sent();
  }
  test::TestObjects objects;
  bus::FakeCanPort port;
  SdoServer server{objects, port, 1'000'000};
};

TEST_F(SdoServerTest, ExpeditedUpload) {
  const bus::CanFrame r = exchange(request(5, {0x40, 0x00, 0x10, 0x00}));
  EXPECT_EQ(r.data[0], 0x43);  // 4 bytes, expedited, size indicated
  EXPECT_EQ(r.data[1], 0x00);
  EXPECT_EQ(r.data[2], 0x10);
  EXPECT_EQ(r.data[4], 0x78);
  EXPECT_EQ(r.data[7], 0x12);
}

TEST_F(SdoServerTest, ExpeditedDownload) {
  const bus::CanFrame r = exchange(request(5, {0x23, 0x00, 0x20, 0x01, 0xE8, 0x03, 0, 0}));
  EXPECT_EQ(r.data[0], 0x60);
  EXPECT_EQ(r.data[3], 0x01);
  EXPECT_EQ(objects.value, 1000u);
}

TEST_F(SdoServerTest, SegmentedUploadAlternatesTheToggle) {
  objects.text = "a sixteen-byte s";  // 16 bytes: 7 + 7 + 2
  bus::CanFrame r = exchange(request(5, {0x40, 0x01, 0x20, 0x00}));
  EXPECT_EQ(r.data[0], 0x41);
  EXPECT_EQ(r.data[4], 16);
  std::string got;
  for (std::uint8_t t : {0x60, 0x70, 0x60}) {
    r = exchange(request(5, {t}));
    EXPECT_EQ(r.data[0] & 0x10, t & 0x10);
    const int n = 7 - ((r.data[0] >> 1) & 7);
    got.append(reinterpret_cast<const char*>(&r.data[1]), static_cast<std::size_t>(n));
    EXPECT_EQ((r.data[0] & 1) != 0, got.size() == 16);
  }
  EXPECT_EQ(got, objects.text);
  EXPECT_FALSE(server.busy());
}

TEST_F(SdoServerTest, SegmentedUploadTogglesWrongIsAborted) {
  objects.text = "more than four bytes";
  exchange(request(5, {0x40, 0x01, 0x20, 0x00}));
  exchange(request(5, {0x60}));
  const bus::CanFrame r = exchange(request(5, {0x60}));  // toggle not alternated
  EXPECT_EQ(abort_of(r), abort_code::kToggleBit);
  EXPECT_EQ(r.data[1], 0x01);
  EXPECT_EQ(r.data[2], 0x20);
  EXPECT_FALSE(server.busy());
}

TEST_F(SdoServerTest, SegmentedDownload) {
  // Initiate with size 10, then 7 + 3 bytes.
  bus::CanFrame r = exchange(request(5, {0x21, 0x01, 0x20, 0x00, 10, 0, 0, 0}));
  EXPECT_EQ(r.data[0], 0x60);
  r = exchange(request(5, {0x00, 'f', 'i', 'e', 'l', 'd', 'g', 'r'}));
  EXPECT_EQ(r.data[0], 0x20);
  r = exchange(request(5, {0x10 | (4 << 1) | 1, 'i', 'd', '!'}));
  EXPECT_EQ(r.data[0], 0x30);
  EXPECT_EQ(objects.text, "fieldgrid!");
}

TEST_F(SdoServerTest, SegmentedDownloadToggleWrongChangesNothing) {
  exchange(request(5, {0x21, 0x01, 0x20, 0x00, 10, 0, 0, 0}));
  exchange(request(5, {0x00, 'f', 'i', 'e', 'l', 'd', 'g', 'r'}));
  const bus::CanFrame r = exchange(request(5, {0x00 | (4 << 1) | 1, 'i', 'd', '!'}));
  EXPECT_EQ(abort_of(r), abort_code::kToggleBit);
  EXPECT_EQ(objects.text, "hello");
  EXPECT_EQ(objects.writes, 0);
}

TEST_F(SdoServerTest, SegmentedDownloadShorterThanIndicatedIsALengthMismatch) {
  exchange(request(5, {0x21, 0x01, 0x20, 0x00, 10, 0, 0, 0}));
  const bus::CanFrame r = exchange(request(5, {0x00 | (4 << 1) | 1, 'a', 'b', 'c'}));
  EXPECT_EQ(abort_of(r), abort_code::kLengthMismatch);
  EXPECT_EQ(objects.writes, 0);
}

TEST_F(SdoServerTest, SegmentedDownloadLongerThanIndicatedIsTooHigh) {
  exchange(request(5, {0x21, 0x01, 0x20, 0x00, 3, 0, 0, 0}));
  const bus::CanFrame r = exchange(request(5, {0x01, 'a', 'b', 'c', 'd', 'e', 'f', 'g'}));
  EXPECT_EQ(abort_of(r), abort_code::kLengthTooHigh);
  EXPECT_EQ(objects.writes, 0);
}

TEST_F(SdoServerTest, DownloadLargerThanTheBufferIsRefusedAtTheInitiate) {
  const bus::CanFrame r = exchange(request(5, {0x21, 0x01, 0x20, 0x00, 0x01, 0x04, 0, 0}));
  EXPECT_EQ(abort_of(r), abort_code::kLengthTooHigh);
}

TEST_F(SdoServerTest, TheDictionarysAbortCodesReachTheClient) {
  EXPECT_EQ(abort_of(exchange(request(5, {0x40, 0x34, 0x12, 0x00}))), abort_code::kNoObject);
  EXPECT_EQ(abort_of(exchange(request(5, {0x40, 0x00, 0x20, 0x07}))), abort_code::kNoSubindex);
  EXPECT_EQ(abort_of(exchange(request(5, {0x40, 0x02, 0x20, 0x00}))), abort_code::kWriteOnly);
  EXPECT_EQ(abort_of(exchange(request(5, {0x23, 0x00, 0x10, 0x00, 1, 2, 3, 4}))),
            abort_code::kReadOnly);
  // A segmented download of a read-only object is refused before its data.
  EXPECT_EQ(abort_of(exchange(request(5, {0x21, 0x00, 0x10, 0x00, 9, 0, 0, 0}))),
            abort_code::kReadOnly);
  EXPECT_FALSE(server.busy());
  // Two bytes for an UNSIGNED32.
  EXPECT_EQ(abort_of(exchange(request(5, {0x2B, 0x00, 0x20, 0x01, 1, 2, 0, 0}))),
            abort_code::kLengthMismatch);
  EXPECT_EQ(abort_of(exchange(request(5, {0x23, 0x00, 0x20, 0x01, 0xE9, 0x03, 0, 0}))),
            abort_code::kValueTooHigh);
  EXPECT_EQ(objects.value, 7u);
}

TEST_F(SdoServerTest, BlockTransferAndStraySegmentsAreInvalidCommands) {
  EXPECT_EQ(abort_of(exchange(request(5, {0xA0, 0x01, 0x20, 0x00}))),
            abort_code::kInvalidCommand);  // block upload
  EXPECT_EQ(abort_of(exchange(request(5, {0xC6, 0x01, 0x20, 0x00, 9, 0, 0, 0}))),
            abort_code::kInvalidCommand);  // block download
  EXPECT_EQ(abort_of(exchange(request(5, {0x60}))), abort_code::kInvalidCommand);
  EXPECT_EQ(abort_of(exchange(request(5, {0x00, 1}))), abort_code::kInvalidCommand);
  bus::CanFrame short_frame = request(5, {0x40, 0x00, 0x10, 0x00});
  short_frame.len = 4;
  EXPECT_EQ(abort_of(exchange(short_frame)), abort_code::kInvalidCommand);
}

TEST_F(SdoServerTest, ASilentClientTimesOut) {
  exchange(request(5, {0x21, 0x01, 0x20, 0x00, 10, 0, 0, 0}), 0);
  port.clear_sent();
  server.poll(1'000'000);  // exactly the timeout: still waiting
  EXPECT_EQ(port.sent_count(), 0u);
  server.poll(1'000'001);
  ASSERT_EQ(port.sent_count(), 1u);
  EXPECT_EQ(abort_of(port.last_sent()), abort_code::kTimeout);
  EXPECT_EQ(server.counters().timeouts.value(), 1u);
  EXPECT_FALSE(server.busy());
  // A segment after the timeout belongs to no transfer.
  EXPECT_EQ(abort_of(exchange(request(5, {0x01, 'a'}), 1'000'002)), abort_code::kInvalidCommand);
  EXPECT_EQ(objects.writes, 0);
}

TEST_F(SdoServerTest, IdleServerNeverTimesOut) {
  server.poll(100'000'000);
  EXPECT_EQ(port.sent_count(), 0u);
}

TEST_F(SdoServerTest, TheClientsAbortEndsTheTransferSilently) {
  exchange(request(5, {0x21, 0x01, 0x20, 0x00, 10, 0, 0, 0}));
  port.clear_sent();
  server.on_request(request(5, {0x80, 0x01, 0x20, 0x00, 0, 0, 0, 0x05}), 0);
  EXPECT_EQ(port.sent_count(), 0u);
  EXPECT_FALSE(server.busy());
  EXPECT_EQ(server.counters().aborts_taken.value(), 1u);
}

TEST_F(SdoServerTest, APendingWriteIsAnsweredOnceItFinished) {
  objects.defer = true;
  port.clear_sent();
  server.on_request(request(5, {0x23, 0x00, 0x20, 0x01, 9, 0, 0, 0}), 0);
  EXPECT_EQ(port.sent_count(), 0u);
  server.poll(5'000'000);  // no timeout while the application writes
  EXPECT_EQ(port.sent_count(), 0u);
  // Meanwhile every request is refused, naming its own object; the write stays pending.
  const bus::CanFrame busy = exchange(request(5, {0x40, 0x00, 0x10, 0x00}));
  EXPECT_EQ(abort_of(busy), abort_code::kDeviceState);
  EXPECT_EQ(busy.data[2], 0x10);
  EXPECT_TRUE(server.busy());
  objects.result = 0;
  port.clear_sent();
  server.poll(5'000'001);
  ASSERT_EQ(port.sent_count(), 1u);
  EXPECT_EQ(port.last_sent().data[0], 0x60);
  EXPECT_EQ(port.last_sent().data[2], 0x20);
  EXPECT_EQ(port.last_sent().data[3], 0x01);
  EXPECT_FALSE(server.busy());
}

TEST_F(SdoServerTest, APendingSegmentedWriteThatFailsIsAborted) {
  objects.defer = true;
  exchange(request(5, {0x21, 0x01, 0x20, 0x00, 3, 0, 0, 0}));
  port.clear_sent();
  server.on_request(request(5, {0x00 | (4 << 1) | 1, 'a', 'b', 'c'}), 0);
  EXPECT_EQ(port.sent_count(), 0u);
  objects.result = abort_code::kCannotStore;
  server.poll(1);
  ASSERT_EQ(port.sent_count(), 1u);
  EXPECT_EQ(abort_of(port.last_sent()), abort_code::kCannotStore);
  EXPECT_EQ(port.last_sent().data[1], 0x01);
  EXPECT_FALSE(server.busy());
}

// A client whose timeout is shorter than the write (python-canopen waits 0.3 s by default)
// aborts; the write still completes, and its late answer would be taken for the client's next
// request: none is sent. The server is free for the next request.
TEST_F(SdoServerTest, AWriteTheClientGaveUpOnIsNotAnsweredLate) {
  objects.defer = true;
  port.clear_sent();
  server.on_request(request(5, {0x23, 0x00, 0x20, 0x01, 9, 0, 0, 0}), 0);
  server.on_request(request(5, {0x80, 0x00, 0x20, 0x01, 0x00, 0x00, 0x04, 0x05}), 1);
  EXPECT_EQ(port.sent_count(), 0u);
  objects.result = 0;
  server.poll(2);
  EXPECT_EQ(port.sent_count(), 0u);
  EXPECT_FALSE(server.busy());
  objects.defer = false;
  const bus::CanFrame next = exchange(request(5, {0x40, 0x00, 0x10, 0x00}));
  EXPECT_EQ(next.data[0], 0x43);
}

TEST_F(SdoServerTest, EmptyStringUploadsAsOneEmptySegment) {
  objects.text.clear();
  bus::CanFrame r = exchange(request(5, {0x40, 0x01, 0x20, 0x00}));
  EXPECT_EQ(r.data[0], 0x41);
  EXPECT_EQ(r.data[4], 0);
  r = exchange(request(5, {0x60}));
  EXPECT_EQ(r.data[0], (7 << 1) | 1);
}

}  // namespace
}  // namespace fg::canopen
