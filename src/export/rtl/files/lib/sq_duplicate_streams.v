// DuplicateStreams: every word of a residual block's input to both its readers.
`default_nettype none
module sq_duplicate_streams #(
  parameter integer WIDTH = 8
) (
  input  wire             ap_clk,
  input  wire             ap_rst_n,
  input  wire [WIDTH-1:0] in_tdata,
  input  wire             in_tvalid,
  output wire             in_tready,
  output wire [WIDTH-1:0] out0_tdata,
  output wire             out0_tvalid,
  input  wire             out0_tready,
  output wire [WIDTH-1:0] out1_tdata,
  output wire             out1_tvalid,
  input  wire             out1_tready,
  output wire             stall_in,
  output wire             stall_out
);
  wire space0, space1;
  wire fire = in_tvalid && space0 && space1;
  assign in_tready = fire;
  assign stall_in = !in_tvalid;
  assign stall_out = in_tvalid && !(space0 && space1);
  sq_out_stage #(.WIDTH(WIDTH), .LATENCY(0)) out0 (
    .ap_clk(ap_clk), .ap_rst_n(ap_rst_n), .reserve(fire), .has_space(space0),
    .wr_data(in_tdata), .wr_valid(fire), .out_tdata(out0_tdata), .out_tvalid(out0_tvalid), .out_tready(out0_tready));
  sq_out_stage #(.WIDTH(WIDTH), .LATENCY(0)) out1 (
    .ap_clk(ap_clk), .ap_rst_n(ap_rst_n), .reserve(fire), .has_space(space1),
    .wr_data(in_tdata), .wr_valid(fire), .out_tdata(out1_tdata), .out_tvalid(out1_tvalid), .out_tready(out1_tready));
endmodule
`default_nettype wire
