// The output side of every unit: a small FIFO behind the unit's pipeline, with
// credits. A unit reserves a slot when it issues a step that will write a word
// `latency` clocks later, and may issue only while `has_space`; the word then always
// finds its slot. `has_space` depends on registered state only, so the reader's
// TREADY never reaches the unit's TREADY combinationally, and with DEPTH = latency + 2
// a unit that is never stalled writes a word every clock; EXTRA more words let it run
// ahead of its reader.
`default_nettype none
module sq_out_stage #(
  parameter integer WIDTH = 8,
  parameter integer LATENCY = 1,
  parameter integer EXTRA = 0
) (
  input  wire             ap_clk,
  input  wire             ap_rst_n,
  input  wire             reserve,   // a step issued now writes a word LATENCY clocks later
  output wire             has_space,
  input  wire [WIDTH-1:0] wr_data,   // that word, when wr_valid
  input  wire             wr_valid,
  output wire [WIDTH-1:0] out_tdata,
  output wire             out_tvalid,
  input  wire             out_tready
);
  localparam integer DEPTH = LATENCY + 2 + EXTRA;
  localparam integer CB = $clog2(DEPTH + 1);
  localparam [CB-1:0] SLOTS = DEPTH[CB-1:0];
  reg [CB-1:0] reserved;  // words held plus words in flight
  wire pop = out_tvalid && out_tready;
  assign has_space = reserved != SLOTS;
  always @(posedge ap_clk) begin
    if (!ap_rst_n) reserved <= {CB{1'b0}};
    else if (reserve && !pop) reserved <= reserved + 1'b1;
    else if (pop && !reserve) reserved <= reserved - 1'b1;
  end
  wire wr_ready;
  wire [CB-1:0] unused_count;
  sq_fifo #(.WIDTH(WIDTH), .DEPTH(DEPTH), .COUNT_BITS(CB)) buffer (
    .ap_clk(ap_clk), .ap_rst_n(ap_rst_n),
    .in_tdata(wr_data), .in_tvalid(wr_valid), .in_tready(wr_ready),
    .out_tdata(out_tdata), .out_tvalid(out_tvalid), .out_tready(out_tready), .limit(SLOTS), .count(unused_count));
  // verilator lint_off UNUSED
  wire unused = &{1'b0, wr_ready, unused_count};
  // verilator lint_on UNUSED
endmodule
`default_nettype wire
